"""Build the Cython kernel.  Directives are set once here for the whole
build; BIAXDEM_CYTHON_DEBUG=1 turns bounds and wraparound checks back on.

The kernel is compiled for the building machine (-march=native: AVX2/FMA
give about 1.6x on the force loop).  Set BIAXDEM_MARCH to another target
(e.g. x86-64-v2) for a binary that must run on other machines, or to an
empty string for the compiler's default.

With GCC the kernel is built twice, profile-guided (BIAXDEM_PGO=0: once):
an instrumented build runs a short training workload (TRAINING below: a
preparation and shears of small packings, frictionless and frictional, and a
tiling large enough for the parallel ranges, about 10 s), then the kernel is
compiled again with that profile (-fprofile-use).  The profile changes the
layout of the machine code (block order, inlining, register allocation), not
its arithmetic: -fno-math-errno and the -march features are the same, so
both builds give the same bits (tests/benchmarks/bench_fingerprint.py).  A
training run that fails leaves the plain build, with a warning.
solver._core.build_info()["pgo"] says which one was installed."""
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import warnings

import numpy  # noqa: F401  (build requirement; kernels use memoryviews only)
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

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


def compiler_command() -> list[str]:
    return (os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc").split()


def is_gcc() -> bool:
    """GCC's -fprofile-generate/-fprofile-use (clang's profiles work differently)."""
    try:
        out = subprocess.run(compiler_command() + ["--version"], capture_output=True, text=True).stdout
    except OSError:
        return False
    return "Free Software Foundation" in out and "clang" not in out


def openmp_flags() -> list[str]:
    """-fopenmp if the compiler accepts it (gcc, clang with libomp); else none,
    and the parallel loops of the kernel run serially."""
    cc = compiler_command()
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


# the training workload of the profile-guided build: the kernel's hot paths (the vector
# walks, frictionless and frictional, the sweeps, list builds, the stress-controlled box,
# the parallel ranges of a large packing on 2 threads); run with the instrumented kernel
TRAINING = """
from solver import _core
from solver.bench import pure_shear
from solver.config import Material, PrepareConfig
from solver.protocols import prepare, tile

def shear(packing, steps, threads):
    _core.set_num_threads(threads)
    kernel, control = pure_shear(packing, steps)
    kernel.advance(steps, control)

for mu in (0.0, 0.5):
    _core.set_num_threads(1)
    packing = prepare(PrepareConfig(n_particles=400, material=Material(mu=mu)))
    shear(packing.copy(), 20000, 1)
    shear(tile(packing, 7, 7), 200, 2)
"""


class ProfileGuidedBuildExt(build_ext):
    """build_ext that compiles solver._core twice with GCC: instrumented, trained
    on TRAINING, then with the profile (see the module docstring)."""

    def build_extension(self, ext):
        if ext.name != "solver._core" or not pgo:
            return super().build_extension(ext)
        plain = (list(ext.extra_compile_args), list(ext.extra_link_args), list(ext.define_macros))
        profile = tempfile.mkdtemp(prefix="biaxdem-pgo-")
        force = self.force
        self.force = True
        try:
            gen = [f"-fprofile-generate={profile}", "-fprofile-update=atomic"]
            ext.extra_compile_args, ext.extra_link_args = plain[0] + gen, plain[1] + gen
            ext.define_macros = plain[2] + [("BIAXDEM_PGO", "1")]
            super().build_extension(ext)
            error = self.train(ext)
            if error is None:
                ext.extra_compile_args = plain[0] + [f"-fprofile-use={profile}", "-fprofile-correction",
                                                     "-Wno-missing-profile"]
                ext.extra_link_args = plain[1]
            else:
                warnings.warn(f"biaxdem: the profile-guided build's training failed ({error}); "
                              "building the kernel without a profile")
                ext.extra_compile_args, ext.extra_link_args, ext.define_macros = plain
            super().build_extension(ext)
        finally:
            self.force = force
            shutil.rmtree(profile, ignore_errors=True)

    def train(self, ext):
        """Run TRAINING on the instrumented kernel, from a copy of the package's Python
        sources with the kernel beside them; returns None or what went wrong."""
        built = self.get_ext_fullpath(ext.name)
        here = os.path.dirname(os.path.abspath(__file__))
        with tempfile.TemporaryDirectory(prefix="biaxdem-train-") as tmp:
            shutil.copytree(os.path.join(here, "solver"), os.path.join(tmp, "solver"),
                            ignore=shutil.ignore_patterns("_core*.so", "_core*.pyd", "*.c", "__pycache__"))
            shutil.copy(built, os.path.join(tmp, "solver", os.path.basename(built)))
            # pip's isolated build environment reaches its build requirements through
            # PYTHONPATH: keep it behind the copy
            path = os.pathsep.join(p for p in (tmp, os.environ.get("PYTHONPATH", "")) if p)
            env = dict(os.environ, PYTHONPATH=path, OMP_NUM_THREADS="2")
            try:
                run = subprocess.run([sys.executable, "-c", TRAINING], cwd=tmp, env=env,
                                     capture_output=True, text=True, timeout=600)
            except (OSError, subprocess.TimeoutExpired) as exc:
                return str(exc)
            if run.returncode != 0:
                return (run.stderr.strip().splitlines() or ["exit status %d" % run.returncode])[-1]
        return None


openmp = openmp_flags()
pgo = not debug and os.environ.get("BIAXDEM_PGO", "1") != "0" and is_gcc()
extensions = [
    Extension("solver._core", ["solver/_core.pyx"], extra_compile_args=compile_args + openmp,
              extra_link_args=openmp, define_macros=macros + [("BIAXDEM_OPENMP", "1" if openmp else "0")]),
]
# the model laws (solver.model._laws) round as Python's float arithmetic does: no FMA
# contraction, whatever -march or CFLAGS say, so predictions keep the bits they had in Python
extensions.append(Extension("solver.model._laws", ["solver/model/_laws.pyx"],
                            extra_compile_args=(["-O2"] if not debug else ["-O0", "-g"]) + ["-ffp-contract=off"]))
setup(ext_modules=cythonize(extensions, compiler_directives=directives, annotate=False),
      cmdclass={"build_ext": ProfileGuidedBuildExt})
