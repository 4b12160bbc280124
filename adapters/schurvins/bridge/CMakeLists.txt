# vio_gym's bridge to SchurVINS: a pybind11 module linked against the libschurvins_core.so
# that `vio-gym build schurvins` built out of tree. Given by that command:
#   SCHURVINS_LIBRARY  the path of libschurvins_core.so
#   SCHURVINS_CMAKE    the schurvins_core.cmake its build wrote (include folders, definitions
#                      and the flags that fix Eigen's ABI: the bridge must compile with them)
#   BRIDGE_OUTPUT_DIR  where the module goes
#   pybind11_DIR, Python_EXECUTABLE
cmake_minimum_required(VERSION 3.16)
project(vio_gym_schurvins_bridge CXX)

include(${SCHURVINS_CMAKE})
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} -pthread -D_LINUX -D_REENTRANT ${SCHURVINS_ABI_FLAGS}")
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -g0")

find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core)
find_package(Boost REQUIRED COMPONENTS system filesystem thread)
find_package(yaml-cpp REQUIRED)

pybind11_add_module(_svo_bridge MODULE svo_bridge.cpp)
target_compile_definitions(_svo_bridge PRIVATE ${SCHURVINS_DEFINITIONS})
target_include_directories(_svo_bridge PRIVATE ${SCHURVINS_INCLUDE_DIRS} ${EIGEN3_INCLUDE_DIR}
    ${OpenCV_INCLUDE_DIRS} ${Boost_INCLUDE_DIRS})
target_link_libraries(_svo_bridge PRIVATE ${SCHURVINS_LIBRARY} ${OpenCV_LIBRARIES} yaml-cpp)
get_filename_component(SCHURVINS_LIBRARY_DIR ${SCHURVINS_LIBRARY} DIRECTORY)
set_target_properties(_svo_bridge PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY ${BRIDGE_OUTPUT_DIR}
    BUILD_RPATH ${SCHURVINS_LIBRARY_DIR}
    INSTALL_RPATH ${SCHURVINS_LIBRARY_DIR})
