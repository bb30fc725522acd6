# A project that uses the generated kinematics as docs/firmware.md tells users to: add_subdirectory of
# the generated c/ folder, and the library target named after the geometry.  Its programs are the
# firmware harness's own (tools/firmware): the vector test in C and, on the host, the C++17
# consumer.  tools/firmware/firmware.py cmake configures it, for the host and for a Cortex-M4F.
cmake_minimum_required(VERSION 3.13)
project(kinematics_consumer LANGUAGES C)

set(KINEMATICS_DIR "" CACHE PATH "the generated c/ folder (OUT/c)")
set(KINEMATICS_NAME "" CACHE STRING "the geometry's name, i.e. the library target")
set(HARNESS_DIR "" CACHE PATH "harness_calls.h and vectors_*.h (tools/firmware/harness.py)")
set(CONSUMER_C_FLAGS "" CACHE STRING "flags for every C file, the library's too (a ;-list)")
option(CONSUMER_CXX "also build the C++17 consumer" OFF)
if(NOT KINEMATICS_DIR OR NOT KINEMATICS_NAME OR NOT HARNESS_DIR)
  message(FATAL_ERROR "set KINEMATICS_DIR, KINEMATICS_NAME and HARNESS_DIR")
endif()

# before add_subdirectory, so that they reach the library's target too
foreach(flag IN LISTS CONSUMER_C_FLAGS)
  add_compile_options("$<$<COMPILE_LANGUAGE:C>:${flag}>")
endforeach()
add_subdirectory("${KINEMATICS_DIR}" kinematics)

string(TOUPPER "${KINEMATICS_NAME}" upper)
if(${upper}_USE_FLOAT)
  set(precision float)
else()
  set(precision double)
endif()
set(firmware "${CMAKE_CURRENT_SOURCE_DIR}/../../tools/firmware")

add_executable(vector_test "${firmware}/target_test.c")
set_target_properties(vector_test PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
target_include_directories(vector_test PRIVATE "${HARNESS_DIR}")
target_compile_definitions(vector_test PRIVATE "VECTORS=\"vectors_${precision}.h\"")
target_link_libraries(vector_test PRIVATE ${KINEMATICS_NAME})

if(CONSUMER_CXX)
  enable_language(CXX)
  add_executable(cxx_consumer "${firmware}/cxx_consumer.cpp")
  set_target_properties(cxx_consumer PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
  target_compile_options(cxx_consumer PRIVATE -Wall -Wextra -Wpedantic -Werror)
  target_include_directories(cxx_consumer PRIVATE "${HARNESS_DIR}")
  target_compile_definitions(cxx_consumer PRIVATE "VECTORS=\"vectors_${precision}.h\"")
  target_link_libraries(cxx_consumer PRIVATE ${KINEMATICS_NAME})
endif()
