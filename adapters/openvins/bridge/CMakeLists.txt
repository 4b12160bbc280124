# vio_gym's bridge to OpenVINS: a bridge of the native plug-in kit (vio_gym_native.hpp,
# vio_gym_add_bridge) linked against an OpenVINS library that `vio-gym build openvins`
# built out of tree. Given by that command:
#   OPENVINS_SOURCE       the OpenVINS tree the library was built from (its headers)
#   OPENVINS_LIBRARY      the path of libov_msckf_lib.so
#   VIO_GYM_NATIVE_CMAKE  the kit's CMake file; BRIDGE_OUTPUT_DIR, pybind11_DIR, Python_EXECUTABLE
cmake_minimum_required(VERSION 3.16)
project(vio_gym_openvins_bridge CXX)

# the library's own language level and ABI-relevant flags (Eigen alignment, no -g3)
set(CMAKE_CXX_STANDARD 14)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG -g0")

include(${VIO_GYM_NATIVE_CMAKE})
find_package(OpenCV REQUIRED)  # all of it: the library uses imgcodecs, features2d, ...
find_package(Boost REQUIRED COMPONENTS system filesystem thread date_time)
find_package(Ceres REQUIRED)

vio_gym_add_bridge(_ov_bridge SOURCES ov_bridge.cpp
    LINK ${OPENVINS_LIBRARY} ${Boost_LIBRARIES} ${CERES_LIBRARIES}
    INCLUDE ${OPENVINS_SOURCE}/ov_msckf/src ${OPENVINS_SOURCE}/ov_core/src ${OPENVINS_SOURCE}/ov_init/src
        ${Boost_INCLUDE_DIRS} ${CERES_INCLUDE_DIRS})
target_compile_definitions(_ov_bridge PRIVATE ROS_AVAILABLE=0 ENABLE_ARUCO_TAGS=0)
