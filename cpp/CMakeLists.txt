# The ettrack C++ runtime: libettrack (the tracker on OpenVINO's C++ API), the tool ettrack-track-cpp, and a
# CMake package (find_package(ettrack)). `make cpp` configures it against the OpenVINO wheel of the project's
# environment: -DOpenVINO_DIR=<site-packages>/openvino/cmake.
cmake_minimum_required(VERSION 3.16)
project(ettrack VERSION 0.3.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(OpenVINO REQUIRED COMPONENTS Runtime)
include(cmake/ettrackOpenCV.cmake)
ettrack_find_opencv(core imgproc imgcodecs videoio)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

# The installed library and tool find OpenVINO where they were linked against it (the wheel's libs folder).
set(CMAKE_INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
set(CMAKE_INSTALL_RPATH_USE_LINK_PATH ON)

add_library(ettrack SHARED
  src/boxes.cpp src/crop.cpp src/manifest.cpp src/openvino_graphs.cpp src/sha256.cpp src/status.cpp
  src/track_math.cpp src/tracker.cpp)
add_library(ettrack::ettrack ALIAS ettrack)
target_include_directories(ettrack PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(ettrack PUBLIC opencv_core PRIVATE opencv_imgproc openvino::runtime nlohmann_json::nlohmann_json)
target_compile_options(ettrack PRIVATE -Wall -Wextra)
# The crops' fixed-point tables must round as x86 OpenCV's do on every CPU: no fused multiply-adds (aarch64's default).
set_source_files_properties(src/crop.cpp PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
set_target_properties(ettrack PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR})

add_executable(ettrack-track-cpp tools/ettrack_track.cpp tools/sources.cpp)
target_link_libraries(ettrack-track-cpp PRIVATE ettrack opencv_imgproc opencv_imgcodecs opencv_videoio nlohmann_json::nlohmann_json
  Threads::Threads)
target_compile_options(ettrack-track-cpp PRIVATE -Wall -Wextra)

install(TARGETS ettrack EXPORT ettrackTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS ettrack-track-cpp RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY include/ettrack DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(EXPORT ettrackTargets NAMESPACE ettrack:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ettrack)
configure_package_config_file(cmake/ettrackConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/ettrackConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ettrack)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/ettrackConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/ettrackConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/ettrackConfigVersion.cmake
  cmake/ettrackOpenCV.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/ettrack)
