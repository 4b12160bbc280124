# vio_gym's native plug-in kit, CMake side: include() this file (the kit's build helper
# passes its path as VIO_GYM_NATIVE_CMAKE) and declare the bridge with
#
#   vio_gym_add_bridge(_my_bridge SOURCES my_bridge.cpp [LINK lib ...] [INCLUDE dir ...])
#
# which makes the pybind11 module TARGET (Release, no debug information), puts
# vio_gym_native.hpp on its include path, links OpenCV's core and any LINK libraries, and
# writes the module into BRIDGE_OUTPUT_DIR with an RPATH to the folders of the LINK
# libraries given as paths.
cmake_minimum_required(VERSION 3.16)

get_filename_component(VIO_GYM_NATIVE_DIR "${CMAKE_CURRENT_LIST_FILE}" DIRECTORY)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core)

function(vio_gym_add_bridge target)
  cmake_parse_arguments(ARG "" "" "SOURCES;LINK;INCLUDE" ${ARGN})
  if(NOT ARG_SOURCES)
    message(FATAL_ERROR "vio_gym_add_bridge(${target}): no SOURCES")
  endif()
  if(NOT BRIDGE_OUTPUT_DIR)
    message(FATAL_ERROR "vio_gym_add_bridge(${target}): BRIDGE_OUTPUT_DIR is not set (build through vio_gym_adapters.native.build)")
  endif()
  pybind11_add_module(${target} MODULE ${ARG_SOURCES})
  target_include_directories(${target} PRIVATE ${VIO_GYM_NATIVE_DIR} ${ARG_INCLUDE}
      ${EIGEN3_INCLUDE_DIR} ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(${target} PRIVATE ${ARG_LINK} ${OpenCV_LIBRARIES})
  set(rpath "")
  foreach(lib IN LISTS ARG_LINK)
    if(IS_ABSOLUTE "${lib}")
      get_filename_component(dir "${lib}" DIRECTORY)
      list(APPEND rpath "${dir}")
    endif()
  endforeach()
  set_target_properties(${target} PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${BRIDGE_OUTPUT_DIR})
  if(rpath)
    set_target_properties(${target} PROPERTIES BUILD_RPATH "${rpath}" INSTALL_RPATH "${rpath}")
  endif()
endfunction()
