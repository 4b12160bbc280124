# vio_gym's bridge to SchurVINS: a bridge of the native plug-in kit (vio_gym_native.hpp,
# vio_gym_add_bridge) linked against the libschurvins_core.so that `vio-gym build
# schurvins` built out of tree. Given by that command:
#   SCHURVINS_LIBRARY     the path of libschurvins_core.so
#   SCHURVINS_CMAKE       the schurvins_core.cmake its build wrote (include folders, definitions
#                         and the flags that fix Eigen's ABI: the bridge must compile with them)
#   VIO_GYM_NATIVE_CMAKE  the kit's CMake file; BRIDGE_OUTPUT_DIR, pybind11_DIR, Python_EXECUTABLE
cmake_minimum_required(VERSION 3.16)
project(vio_gym_schurvins_bridge CXX)

include(${SCHURVINS_CMAKE})
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} -pthread -D_LINUX -D_REENTRANT ${SCHURVINS_ABI_FLAGS}")
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -g0")

include(${VIO_GYM_NATIVE_CMAKE})
find_package(Boost REQUIRED COMPONENTS system filesystem thread)
find_package(yaml-cpp REQUIRED)

vio_gym_add_bridge(_svo_bridge SOURCES svo_bridge.cpp
    LINK ${SCHURVINS_LIBRARY} yaml-cpp
    INCLUDE ${SCHURVINS_INCLUDE_DIRS} ${Boost_INCLUDE_DIRS})
target_compile_definitions(_svo_bridge PRIVATE ${SCHURVINS_DEFINITIONS})
