# A project of someone else's that uses an installed FDPE: find_package(fdpe) -> fdpe::core,
# and with COMPONENTS sim -> fdpe::sim (the simulator, the scenarios, the YAML loader).
cmake_minimum_required(VERSION 3.25)
project(fdpe_consumer LANGUAGES CXX)
find_package(fdpe 0.1 REQUIRED COMPONENTS core sim)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE fdpe::core)
add_executable(consumer-sim sim.cpp)
target_link_libraries(consumer-sim PRIVATE fdpe::sim)
