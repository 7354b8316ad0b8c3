# A user's project built against an installed ettrack: cmake -DCMAKE_PREFIX_PATH=<prefix> (tests/test_cpp.py).
cmake_minimum_required(VERSION 3.16)
project(ettrack_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(ettrack 0.3 REQUIRED)
ettrack_find_opencv(imgcodecs)  # the helper find_package(ettrack) brings: OpenCV with or without OpenCVConfig.cmake
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE ettrack::ettrack opencv_imgcodecs)
