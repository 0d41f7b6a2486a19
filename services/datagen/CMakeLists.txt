add_executable(fdpe-datagen main.cpp datagen_app.cpp)
target_link_libraries(fdpe-datagen PRIVATE fdpe_dds fdpe_security fdpe_problem fdpe_report fdpe_runtime CLI11::CLI11 fdpe_flags)
