# vio_gym's bridge to OpenVINS: a pybind11 module linked against an OpenVINS library that
# `vio-gym build openvins` built out of tree. Given by that command:
#   OPENVINS_SOURCE   the OpenVINS tree the library was built from (its headers)
#   OPENVINS_LIBRARY  the path of libov_msckf_lib.so
#   BRIDGE_OUTPUT_DIR where the module goes
#   pybind11_DIR, Python_EXECUTABLE
cmake_minimum_required(VERSION 3.16)
project(vio_gym_openvins_bridge CXX)

# the library's own language level and ABI-relevant flags (Eigen alignment, no -g3)
set(CMAKE_CXX_STANDARD 14)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG -g0")

find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED)
find_package(Boost REQUIRED COMPONENTS system filesystem thread date_time)
find_package(Ceres REQUIRED)

pybind11_add_module(_ov_bridge MODULE ov_bridge.cpp)
target_compile_definitions(_ov_bridge PRIVATE ROS_AVAILABLE=0 ENABLE_ARUCO_TAGS=0)
target_include_directories(_ov_bridge PRIVATE
    ${OPENVINS_SOURCE}/ov_msckf/src ${OPENVINS_SOURCE}/ov_core/src ${OPENVINS_SOURCE}/ov_init/src
    ${EIGEN3_INCLUDE_DIR} ${Boost_INCLUDE_DIRS} ${CERES_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(_ov_bridge PRIVATE ${OPENVINS_LIBRARY} ${OpenCV_LIBRARIES} ${Boost_LIBRARIES}
    ${CERES_LIBRARIES})
get_filename_component(OPENVINS_LIBRARY_DIR ${OPENVINS_LIBRARY} DIRECTORY)
set_target_properties(_ov_bridge PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY ${BRIDGE_OUTPUT_DIR}
    BUILD_RPATH ${OPENVINS_LIBRARY_DIR}
    INSTALL_RPATH ${OPENVINS_LIBRARY_DIR})
