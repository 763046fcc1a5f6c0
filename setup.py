"""Build the Cython kernel.  Directives are set once here for the whole
build; BIAXDEM_CYTHON_DEBUG=1 turns bounds and wraparound checks back on.

The kernel is compiled for the building machine (-march=native: AVX2/FMA
give about 1.6x on the force loop).  Set BIAXDEM_MARCH to another target
(e.g. x86-64-v2) for a binary that must run on other machines, or to an
empty string for the compiler's default."""
import os

import numpy  # noqa: F401  (build requirement; kernels use memoryviews only)
from Cython.Build import cythonize
from setuptools import Extension, setup

debug = os.environ.get("BIAXDEM_CYTHON_DEBUG") == "1"
directives = {
    "language_level": 3,
    "boundscheck": debug,
    "wraparound": debug,
    "initializedcheck": debug,
    "cdivision": not debug,
    "nonecheck": False,
}
march = os.environ.get("BIAXDEM_MARCH", "native")
compile_args = ["-O3", "-fno-math-errno"] + ([f"-march={march}"] if march else []) if not debug else ["-O0", "-g"]
# the build's arithmetic, readable as solver._core.build_info(): a golden file is
# bit for bit only for the same compiler and instruction set (FMA contraction rounds)
macros = [("BIAXDEM_MARCH", '"%s"' % (march if not debug else "")),
          ("BIAXDEM_COMPILE_ARGS", '"%s"' % " ".join(compile_args))]


def openmp_flags() -> list[str]:
    """-fopenmp if the compiler accepts it (gcc, clang with libomp); else none,
    and the parallel loops of the kernel run serially."""
    import subprocess
    import sysconfig
    import tempfile

    cc = (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "omp.c")
        with open(src, "w") as f:
            f.write("#include <omp.h>\nint main(void) { return omp_get_max_threads() < 1; }\n")
        try:
            ok = subprocess.run(cc + ["-fopenmp", src, "-o", os.path.join(tmp, "omp")],
                                capture_output=True).returncode == 0
        except OSError:
            ok = False
    return ["-fopenmp"] if ok and os.environ.get("BIAXDEM_OPENMP", "1") != "0" else []


openmp = openmp_flags()
extensions = [
    Extension("solver._core", ["solver/_core.pyx"], extra_compile_args=compile_args + openmp,
              extra_link_args=openmp, define_macros=macros + [("BIAXDEM_OPENMP", "1" if openmp else "0")]),
]
# the model laws (solver.model._laws) round as Python's float arithmetic does: no FMA
# contraction, whatever -march or CFLAGS say, so predictions keep the bits they had in Python
extensions.append(Extension("solver.model._laws", ["solver/model/_laws.pyx"],
                            extra_compile_args=(["-O2"] if not debug else ["-O0", "-g"]) + ["-ffp-contract=off"]))
setup(ext_modules=cythonize(extensions, compiler_directives=directives, annotate=False))
