# OpenCV for ettrack: its CMake package where there is one (libopencv-dev, a source build), else the Debian
# module packages (libopencv-core-dev, -imgproc-dev, -imgcodecs-dev, -videoio-dev) that ship headers and
# libraries but no OpenCVConfig.cmake (that comes with libopencv-dev, 261 packages). Either way the targets
# opencv_<module> exist afterwards.
macro(ettrack_find_opencv)
  set(_ettrack_cv_modules ${ARGN})
  find_package(OpenCV QUIET CONFIG COMPONENTS ${_ettrack_cv_modules})
  if(NOT OpenCV_FOUND)
    find_path(ETTRACK_OPENCV_INCLUDE_DIR opencv2/core.hpp PATH_SUFFIXES opencv4 REQUIRED)
    foreach(_m IN LISTS _ettrack_cv_modules)
      if(NOT TARGET opencv_${_m})
        find_library(ETTRACK_OPENCV_${_m}_LIBRARY opencv_${_m} REQUIRED)
        add_library(opencv_${_m} SHARED IMPORTED)
        set_target_properties(opencv_${_m} PROPERTIES IMPORTED_LOCATION "${ETTRACK_OPENCV_${_m}_LIBRARY}"
          INTERFACE_INCLUDE_DIRECTORIES "${ETTRACK_OPENCV_INCLUDE_DIR}")
      endif()
    endforeach()
    message(STATUS "ettrack: OpenCV modules ${_ettrack_cv_modules} from ${ETTRACK_OPENCV_INCLUDE_DIR} (no OpenCVConfig.cmake)")
  endif()
endmacro()
