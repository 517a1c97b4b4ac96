# The Fast DDS peer of tests/ros2/test_fastdds.py, against Debian's Fast DDS 2.9 (libfastrtps-dev,
# libfastcdr-dev). The types are fastddsgen's output, committed (generated/), so no Java is needed.
cmake_minimum_required(VERSION 3.16)
project(fastdds_peer CXX)

set(CMAKE_CXX_STANDARD 14)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)

add_executable(fastdds_peer peer.cpp generated/ros_camera.cxx generated/ros_cameraPubSubTypes.cxx)
target_include_directories(fastdds_peer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(fastdds_peer fastrtps fastcdr)
