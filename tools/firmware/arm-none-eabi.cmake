# CMake toolchain file: bare-metal Cortex-M4F with a single-precision FPU, GNU Arm toolchain
# (arm-none-eabi-gcc and newlib, as Debian's gcc-arm-none-eabi and libnewlib-arm-none-eabi).
#   cmake -S . -B build-m4f -DCMAKE_TOOLCHAIN_FILE=tools/firmware/arm-none-eabi.cmake -DTRICEPT_USE_FLOAT=ON
# Executables link with newlib's nosys stubs: they build, they do not run by themselves (a real
# board brings its startup code and linker script; tools/firmware/startup.c and link.ld are ours
# for QEMU).
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)

set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_CXX_COMPILER arm-none-eabi-g++)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
# the compiler check links no test executable (that would need a board's startup code)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)

set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16")
set(CMAKE_CXX_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16")
set(CMAKE_EXE_LINKER_FLAGS_INIT "--specs=nosys.specs")

set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
