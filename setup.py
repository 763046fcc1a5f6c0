"""Build the Cython kernel.  Directives are set once here for the whole
build; BIAXDEM_CYTHON_DEBUG=1 turns bounds and wraparound checks back on."""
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
compile_args = ["-O3"] if not debug else ["-O0", "-g"]
extensions = [
    Extension("solver._core", ["solver/_core.pyx"], extra_compile_args=compile_args),
]
setup(ext_modules=cythonize(extensions, compiler_directives=directives, annotate=False))
