# vio_gym's own build of SchurVINS's core (SVO 2.0 with the Schur-complement VIO), without
# ROS, catkin, loop closing, the global map or the GPU paths, over the UNMODIFIED source
# tree that `vio-gym build schurvins` extracted. Given by that command:
#   SCHURVINS_ROOT  the folder holding SchurVINS/, minkindr/, eigen_checks/ and fast_neon/
#   STANDIN_DIR     a folder with the one empty stand-in header (vikit/params_helper.h: a ROS
#                   parameter helper that svo/frame_handler_base.h includes and does not use)
# It produces one shared library, libschurvins_core.so, holding the core packages' sources
# as upstream's CMakeLists list them (svo, svo_common, svo_direct, svo_tracker, svo_img_align
# (CPU), svo_vio_common, rpg_common, vikit_common, vikit_cameras, vikit_solver, fast_neon's
# x86 sources). Upstream's flags minus -Werror and -march=native, without -g.
cmake_minimum_required(VERSION 3.16)
project(vio_gym_schurvins_core CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
option(SCHURVINS_MARCH_NATIVE "compile with -march=native (upstream's default; off: portable)" OFF)

# upstream's svo_cmake/cmake/Modules/SvoSetup.cmake, minus -Werror, -march=native and the
# loop-closing / ROS definitions; the flags that change Eigen's ABI (-mno-avx) are exported
# to the bridge through SCHURVINS_ABI_FLAGS
set(SCHURVINS_ABI_FLAGS "-mmmx -msse -msse2 -msse3 -mssse3 -mno-avx")
if(SCHURVINS_MARCH_NATIVE)
  set(SCHURVINS_ABI_FLAGS "-march=native")
endif()
set(CMAKE_CXX_FLAGS "${CMAKE_CXX_FLAGS} -pthread -D_LINUX -D_REENTRANT ${SCHURVINS_ABI_FLAGS} -w")
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -g0 -fomit-frame-pointer -fno-signed-zeros -fno-math-errno -funroll-loops -ffast-math -fno-finite-math-only")

find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d video calib3d highgui)
find_package(Boost REQUIRED COMPONENTS system filesystem thread)
find_package(yaml-cpp REQUIRED)
find_package(opengv QUIET)
find_library(GLOG_LIBRARY glog REQUIRED)
find_library(GFLAGS_LIBRARY gflags REQUIRED)
if(NOT opengv_FOUND)
  find_library(OPENGV_LIBRARY opengv REQUIRED)
else()
  set(OPENGV_LIBRARY opengv)
endif()

set(S ${SCHURVINS_ROOT}/SchurVINS)
set(CORE_SOURCES
  ${S}/svo/src/frame_handler_mono.cpp ${S}/svo/src/frame_handler_stereo.cpp
  ${S}/svo/src/frame_handler_array.cpp ${S}/svo/src/frame_handler_base.cpp
  ${S}/svo/src/map.cpp ${S}/svo/src/pose_optimizer.cpp ${S}/svo/src/schur_vins.cpp
  ${S}/svo/src/initialization.cpp ${S}/svo/src/reprojector.cpp ${S}/svo/src/imu_handler.cpp
  ${S}/svo/src/stereo_triangulation.cpp ${S}/svo/src/io.cpp
  ${S}/svo_common/src/frame.cpp ${S}/svo_common/src/point.cpp ${S}/svo_common/src/local_feature.cpp
  ${S}/svo_direct/src/patch_warp.cpp ${S}/svo_direct/src/feature_alignment.cpp
  ${S}/svo_direct/src/feature_detection.cpp ${S}/svo_direct/src/feature_detection_utils.cpp
  ${S}/svo_direct/src/matcher.cpp ${S}/svo_direct/src/depth_filter.cpp
  ${S}/svo_direct/src/depth_estimation.cpp ${S}/svo_direct/src/elder_zucker.cpp
  ${S}/svo_tracker/src/feature_tracking_types.cpp ${S}/svo_tracker/src/feature_tracking_utils.cpp
  ${S}/svo_tracker/src/feature_tracking_viz.cpp ${S}/svo_tracker/src/feature_tracker.cpp
  ${S}/svo_img_align/src/sparse_img_align_base.cpp ${S}/svo_img_align/src/sparse_img_align.cpp
  ${S}/svo_vio_common/src/vio_common.cpp
  ${S}/rpg_common/src/fs.cpp
  ${S}/vikit/vikit_common/src/homography.cpp ${S}/vikit/vikit_common/src/math_utils.cpp
  ${S}/vikit/vikit_common/src/performance_monitor.cpp ${S}/vikit/vikit_common/src/sample.cpp
  ${S}/vikit/vikit_common/src/user_input_thread.cpp ${S}/vikit/vikit_common/src/vision.cpp
  ${S}/vikit/vikit_cameras/src/camera_factory.cpp ${S}/vikit/vikit_cameras/src/ncamera.cpp
  ${S}/vikit/vikit_cameras/src/camera_geometry_base.cpp
  ${S}/vikit/vikit_cameras/src/camera_yaml_serialization.cpp
  ${S}/vikit/vikit_cameras/src/equidistant_fisheye_geometry.cpp
  ${S}/vikit/vikit_cameras/src/equidistant_fisheye_projection.cpp
  ${S}/vikit/vikit_cameras/src/omni_geometry.cpp ${S}/vikit/vikit_cameras/src/omni_projection.cpp
  ${S}/vikit/vikit_cameras/src/ncamera_yaml_serialization.cpp
  ${S}/vikit/vikit_solver/src/robust_cost.cpp
  ${SCHURVINS_ROOT}/fast_neon/src/fast_9.cpp ${SCHURVINS_ROOT}/fast_neon/src/fast_10.cpp
  ${SCHURVINS_ROOT}/fast_neon/src/fast_10_score.cpp ${SCHURVINS_ROOT}/fast_neon/src/nonmax_3x3.cpp
  ${SCHURVINS_ROOT}/fast_neon/src/faster_corner_10_sse.cpp
)
set(SCHURVINS_INCLUDE_DIRS
  ${STANDIN_DIR}
  ${S}/svo/include ${S}/svo_common/include ${S}/svo_direct/include ${S}/svo_tracker/include
  ${S}/svo_img_align/include ${S}/svo_vio_common/include ${S}/rpg_common/include
  ${S}/vikit/vikit_common/include ${S}/vikit/vikit_cameras/include ${S}/vikit/vikit_solver/include
  ${SCHURVINS_ROOT}/minkindr/minkindr/include ${SCHURVINS_ROOT}/eigen_checks/include
  ${SCHURVINS_ROOT}/fast_neon/include)
set(SCHURVINS_DEFINITIONS SVO_USE_OPENGV SVO_DEPTHFILTER_IN_REPROJECTOR)

add_library(schurvins_core SHARED ${CORE_SOURCES})
target_compile_definitions(schurvins_core PUBLIC ${SCHURVINS_DEFINITIONS})
target_include_directories(schurvins_core PUBLIC ${SCHURVINS_INCLUDE_DIRS} ${EIGEN3_INCLUDE_DIR}
  ${OpenCV_INCLUDE_DIRS} ${Boost_INCLUDE_DIRS})
target_link_libraries(schurvins_core PUBLIC ${OpenCV_LIBRARIES} ${Boost_LIBRARIES} yaml-cpp
  ${OPENGV_LIBRARY} ${GLOG_LIBRARY} ${GFLAGS_LIBRARY} pthread)

# what the bridge's build reads (include folders, definitions, ABI flags)
file(WRITE ${CMAKE_BINARY_DIR}/schurvins_core.cmake
  "set(SCHURVINS_INCLUDE_DIRS \"${SCHURVINS_INCLUDE_DIRS}\")\n"
  "set(SCHURVINS_DEFINITIONS \"${SCHURVINS_DEFINITIONS}\")\n"
  "set(SCHURVINS_ABI_FLAGS \"${SCHURVINS_ABI_FLAGS}\")\n")
