cmake_minimum_required(VERSION 3.15...3.30)
project(${SKBUILD_PROJECT_NAME} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

set(PYBIND11_FINDPYTHON ON)
find_package(pybind11 CONFIG REQUIRED)

# coil._magnet: the magnetic-attachment geometry used by Magnetic Blocks.
pybind11_add_module(_magnet cpp/magnet.cpp cpp/bindings.cpp)
target_include_directories(_magnet PRIVATE cpp)

install(TARGETS _magnet LIBRARY DESTINATION coil)
