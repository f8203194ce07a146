#pragma once
// Force-included (-include) before the ITK headers in clang builds only (scripts/build_asan.sh: the
// sanitizer and fuzz tree). Debian's ITK 5.2 headers were generated for GCC alone:
// itk_compiler_detection.h stops with "Unsupported compiler" for clang. ITK's own headers are the same
// C++17 for both compilers, so its detection runs here as GCC 12 would see it (clang is GCC-compatible for
// everything the detected features select: attributes, alignas, thread_local); the compiler macros are
// restored afterwards, so nothing else sees the change.
#if defined(__clang__)
#pragma push_macro("__clang__")
#pragma push_macro("__GNUC__")
#pragma push_macro("__GNUC_MINOR__")
#pragma clang diagnostic push
#pragma clang diagnostic ignored "-Wbuiltin-macro-redefined"
#undef __clang__
#undef __GNUC__
#undef __GNUC_MINOR__
#define __GNUC__ 12
#define __GNUC_MINOR__ 2
#include <itk_compiler_detection.h>
#pragma pop_macro("__GNUC_MINOR__")
#pragma pop_macro("__GNUC__")
#pragma pop_macro("__clang__")
#pragma clang diagnostic pop
#endif
