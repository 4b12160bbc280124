# The example's bridge: the kit's CMake function does everything (pybind11 module, the kit's
# header, OpenCV, output folder). Built by vio_gym_adapters.native.build.build_bridge.
cmake_minimum_required(VERSION 3.16)
project(vio_gym_stereo_vo CXX)
set(CMAKE_CXX_STANDARD 17)
include(${VIO_GYM_NATIVE_CMAKE})
find_package(OpenCV REQUIRED COMPONENTS core imgproc video calib3d)
vio_gym_add_bridge(_stereo_vo SOURCES stereo_vo.cpp LINK ${OpenCV_LIBRARIES})
