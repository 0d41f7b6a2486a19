# fdpe_security: DDS-Security identities, governance and permissions of a swarm, the certificates
# `fdpe-swarm certs` writes, and the checks a participant runs on its files (OpenSSL libcrypto).
add_library(fdpe_security STATIC security.cpp)
add_library(fdpe::security ALIAS fdpe_security)
target_include_directories(fdpe_security PUBLIC $<BUILD_INTERFACE:${FDPE_SOURCE_DIR}/include>)
target_link_libraries(fdpe_security PUBLIC fdpe_config PRIVATE fdpe_problem OpenSSL::Crypto fdpe_flags)
set_target_properties(fdpe_security PROPERTIES POSITION_INDEPENDENT_CODE ON)
