"""Compiled window solvers: generate C for the NLP functions, compile them with a C compiler, cache and load them.

Over 400 lines because generating, compiling, caching and loading are one pipeline whose cache key, locking and
integrity checks must agree (DESIGN.md, "cache"); each stage is a short function below. The functions compiled are
:func:`casadi_hri.core.nlp_functions.solver_functions`; :func:`casadi_hri.core.factory.make_solver` turns a
loaded library into a window solver.

The cache (DESIGN.md):

- key: SHA-256 of :meth:`Problem.structure_key` plus the backend, the compiler, its version and the flags;
- location: ``$CASADI_HRI_CACHE``, else ``~/.cache/casadi_hri``; one ``<key>.so`` and ``<key>.json`` per key;
- writes go to a temporary file that is then renamed; the metadata (written last) holds the SHA-256 of the ``.so``,
  so a corrupt, truncated or foreign artifact, or one from another CasADi version, is rebuilt, never loaded;
- the library holds the key it was built for (``casadi_hri_key()`` returns it), and a cached library is used only
  when it holds its key: metadata forged to point at the library of another structure (even one of the same shape)
  is rebuilt, never loaded;
- a per-key ``fcntl`` lock serialises concurrent builds of the same key; the second builder loads the first's. The
  lock file is removed when released, and a build removes the lock files and ``.build-<key>-*`` folders that no
  running build holds (left by a killed process).
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import casadi as ca

from casadi_hri import storage
from casadi_hri.core.nlp_functions import solver_functions
from casadi_hri.core.problem import Problem
from casadi_hri.core.solver import HESSIAN_COUNTER, SolverOptions, problem_nlpsol_options
from casadi_hri.exceptions import CasadiHriError, CodegenError

LOG = logging.getLogger(__name__)  # the build's progress at INFO (the callback ``progress`` gets the same lines)

DEFAULT_FLAGS = ("-O3", "-march=native")  # chosen by scripts/codegen_flags.py (results/codegen_flags.md)
# Bump when the generated functions change in a way the structure key cannot see.
# 2: the library exports its key (casadi_hri_key); 3: outputs clipped to +-OUTPUT_BOUND; 5: the helpers
# (Problem.window_function, .filter_function) and the Hessian counter; 7: mapped; 8: no Hessian counter; 9: the
# Hessian counter again (see generate_c)
CODEGEN_VERSION = 9
PROGRESS_PERIOD = 5.0  # seconds between "still compiling" messages
KEY_SYMBOL = "casadi_hri_key"
STALE_BUILD_AGE = 86400.0  # [s] a .build-* folder of an older version (no key in its name) this old is removed


@dataclass(frozen=True)
class Artifact:
    """Metadata of a compiled solver in the cache.

    Attributes:
        key: the cache key (SHA-256 hex).
        path: the shared object.
        backend: "ipopt" or "fatrop".
        compiler: compiler command.
        compiler_version: first line of ``<compiler> --version``.
        flags: compiler flags.
        casadi_version: CasADi version the C was generated with.
        sha256: SHA-256 of the shared object.
        size: size of the shared object [bytes].
        c_lines: lines of generated C.
        generate_time: time to build the functions and write the C [s].
        compile_time: compiler wall time [s].
    """

    key: str
    path: str
    backend: str
    compiler: str
    compiler_version: str
    flags: tuple[str, ...]
    casadi_version: str
    sha256: str
    size: int
    c_lines: int
    generate_time: float
    compile_time: float


def _compiler_version(compiler: str) -> str:
    if shutil.which(compiler) is None:
        raise CodegenError(
            f"C compiler {compiler!r} not found on PATH; install it (e.g. apt-get install gcc), choose another "
            "with --compiler, or use the interpreted solver with --no-codegen"
        )
    out = subprocess.run([compiler, "--version"], capture_output=True, text=True, check=False)
    return (out.stdout or out.stderr).splitlines()[0] if (out.stdout or out.stderr) else compiler


def generate_c(problem: Problem, options: SolverOptions, folder: Path, name: str, key: str) -> Path:
    """Write the C of :func:`solver_functions` to ``<folder>/<name>.c``, with ``casadi_hri_key()`` returning ``key``
    (SHA-256 hex), and return its path."""
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for function in solver_functions(problem, options.backend).values():
        generator.add(function)
    c_file = Path(generator.generate(f"{folder}{os.sep}"))
    # Count the Lagrangian Hessian's evaluations (one per solver iteration): WindowSolver reads the iterations of a
    # converged fatrop solve there instead of converting casadi's statistics dict to Python after every solve. One
    # counter per loaded library: two solvers of one library solving in two threads at once would share it.
    code = c_file.read_text()
    if code.count(_HESSIAN_ENTRY) != 1:
        raise CodegenError(f"casadi {ca.__version__} generated nlp_hess_l in an unexpected form; cannot count it")
    counter = f"CASADI_SYMBOL_EXPORT unsigned long long {HESSIAN_COUNTER} = 0;\n"
    c_file.write_text(code.replace(_HESSIAN_ENTRY, f"{counter}{_HESSIAN_ENTRY}\n  ++{HESSIAN_COUNTER};"))
    with open(c_file, "a") as f:
        f.write("\n/* The cache key this library was built for (casadi_hri.core.codegen._key_marker). */\n")
        f.write(f'const char* {KEY_SYMBOL}(void) {{ return "{_key_marker(key).decode()}" + {len(KEY_SYMBOL) + 1}; }}\n')
    return c_file


_HESSIAN_ENTRY = (
    "CASADI_SYMBOL_EXPORT int nlp_hess_l(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
    "int mem){"
)


def _key_marker(key: str) -> bytes:
    """The bytes that a library built for ``key`` holds (the string its ``casadi_hri_key()`` returns the tail of)."""
    return f"{KEY_SYMBOL}={key}".encode()


def _inspect(path: Path, key: str) -> tuple[str, bool]:
    """The SHA-256 of the shared object at ``path`` and whether it was built for ``key`` (holds its marker).

    The marker is searched in the file, not through ``dlopen``: a library file rewritten in place while mapped would
    crash the process (SIGBUS).
    """
    data = path.read_bytes()
    return hashlib.sha256(data).hexdigest(), _key_marker(key) in data


def compiled_options(problem: Problem, options: SolverOptions) -> dict:
    """The nlpsol options of a compiled solver (Ipopt's library holds no ``nlp_grad``: ``lam_p`` is not computed)."""
    opts = problem_nlpsol_options(problem, options, False)
    if options.backend == "ipopt":
        opts["no_nlp_grad"] = True
    return opts


_CPU_LINES = ("model name", "flags", "Features", "CPU implementer", "CPU part")  # x86 and Arm /proc/cpuinfo


@functools.cache
def native_target(compiler: str, flags: tuple[str, ...]) -> str:
    """What the ``native`` flags (``-march=native``, ``-mtune=native``) resolve to on this host, or "" without them.

    Code built for one CPU may not run on another, so this enters the cache key: a cache folder shared between
    machines never hands one machine's build to the other. It is the target options the compiler resolves
    (``-Q --help=target``), or the CPU description of /proc/cpuinfo when the compiler cannot print them. Asked
    once per process for each (compiler, flags): the host does not change while it runs.
    """
    native = [flag for flag in flags if flag.endswith("=native")]
    if not native:
        return ""
    out = subprocess.run([compiler, *native, "-Q", "--help=target"], capture_output=True, text=True, check=False)
    if out.returncode == 0 and out.stdout.strip():
        return out.stdout
    cpuinfo = Path("/proc/cpuinfo")
    text = cpuinfo.read_text() if cpuinfo.is_file() else ""
    return "\n".join(line for line in text.splitlines() if line.startswith(_CPU_LINES))


def cache_key(
    problem: Problem, backend: str, compiler: str, compiler_version: str, flags: Sequence[str], target: str = ""
) -> str:
    """SHA-256 of the problem's structure, the backend, the compiler, its flags and the :func:`native_target`."""
    extra = json.dumps(
        {
            "codegen": CODEGEN_VERSION,
            "backend": backend,
            "compiler": compiler,
            "compiler_version": compiler_version,
            "flags": list(flags),
            "target": hashlib.sha256(target.encode()).hexdigest() if target else "",
        },
        sort_keys=True,
    )
    return problem.structure_key(extra)


@contextmanager
def _locked(path: Path, wait: bool = True) -> Iterator[bool]:
    """Hold an exclusive ``flock`` on ``path`` (True), or yield False at once when ``wait`` is False and another
    process holds it. The file is removed on release, so no lock file outlives its holder; a waiter that finds its
    file removed locks the new one."""
    while True:
        handle = open(path, "a")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            handle.close()
            yield False
            return
        try:
            current = os.stat(path).st_ino == os.fstat(handle.fileno()).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        handle.close()
    try:
        yield True
    finally:
        path.unlink(missing_ok=True)
        handle.close()


_BUILD_PREFIX = ".build-"
_KEY_LENGTH = 64


def _remove_orphans(folder: Path, key: str) -> None:
    """Remove what killed builds left in the cache: ``.build-<key>-*`` folders and ``<key>.lock`` files whose key no
    running build holds (we hold ``key``'s lock), and key-less ``.build-*`` folders older than STALE_BUILD_AGE."""
    for build in folder.glob(f"{_BUILD_PREFIX}*"):
        if not build.is_dir():
            continue
        other = build.name[len(_BUILD_PREFIX) :][:_KEY_LENGTH]
        if len(other) != _KEY_LENGTH or not all(c in "0123456789abcdef" for c in other):
            try:
                stale = time.time() - os.path.getmtime(build) > STALE_BUILD_AGE
            except FileNotFoundError:  # removed by another build meanwhile
                continue
            if stale:
                shutil.rmtree(build, ignore_errors=True)
        elif other == key:
            shutil.rmtree(build, ignore_errors=True)
        else:
            with _locked(folder / f"{other}.lock", wait=False) as free:
                if free:
                    shutil.rmtree(build, ignore_errors=True)
    for lock in folder.glob("*.lock"):
        if lock.stem != key:
            with _locked(lock, wait=False):
                pass  # removed when released, unless a running build holds it


def read_artifact(folder: Path, key: str) -> Artifact | None:
    """The valid cached artifact of ``key``, or None when it is missing, corrupt, truncated or stale."""
    meta, so = folder / f"{key}.json", folder / f"{key}.so"
    try:
        data = json.loads(storage.read_limited(meta, "MAX_CONFIG_BYTES", "cache metadata"))
        artifact = Artifact(**{**data, "flags": tuple(data["flags"])})
    except (OSError, ValueError, TypeError, KeyError, RecursionError, CasadiHriError):
        return None
    if artifact.key != key or artifact.casadi_version != ca.__version__ or not so.is_file():
        return None
    try:
        if so.stat().st_size != artifact.size or _inspect(so, key) != (artifact.sha256, True):
            return None  # corrupt, or the library of another structure behind consistent metadata
    except OSError:
        return None
    return replace(artifact, path=str(so))  # the file that was checked, wherever the cache now lives


def _compile(
    compiler: str, flags: Sequence[str], c_file: Path, so_file: Path, progress: Callable[[str], None] | None
) -> float:
    command = [compiler, "-shared", "-fPIC", *flags, str(c_file), "-o", str(so_file), "-lm"]
    start = time.perf_counter()
    with tempfile.TemporaryFile(mode="w+") as errors:
        try:
            proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=errors)
        except OSError as e:
            raise CodegenError(f"cannot run {compiler!r} ({e}); use --no-codegen for the interpreted solver") from None
        while True:
            try:
                code = proc.wait(timeout=PROGRESS_PERIOD)
                break
            except subprocess.TimeoutExpired:
                _report(progress, f"  still compiling ({time.perf_counter() - start:.0f} s)...")
        if code != 0:
            errors.seek(0)
            tail = " | ".join(errors.read().strip().splitlines()[-3:])
            raise CodegenError(f"{' '.join(command)} failed with status {code}: {tail}")
    return time.perf_counter() - start


def build_artifact(
    problem: Problem,
    options: SolverOptions,
    *,
    flags: Sequence[str] | None = None,
    compiler: str = "gcc",
    cache_dir: Path | None = None,
    progress: Callable[[str], None] | None = None,
    force: bool = False,
) -> tuple[Artifact, bool]:
    """Generate, compile and cache the solver of ``problem`` (or find it in the cache).

    Args:
        problem: the symbolic problem.
        options: solver options (the backend is part of the key; numerical options are not).
        flags: compiler flags (default ``DEFAULT_FLAGS``).
        compiler: C compiler command.
        cache_dir: cache folder (default :func:`cache_dir`).
        progress: called with one-line progress messages.
        force: rebuild even if a valid artifact exists.

    Returns:
        The artifact and whether it was built now (False: loaded from the cache).

    Raises:
        CodegenError: no compiler, or the compiler failed.
    """
    flags = tuple(DEFAULT_FLAGS if flags is None else flags)
    folder = Path(cache_dir) if cache_dir is not None else storage.cache_dir()
    version = _compiler_version(compiler)
    key = cache_key(problem, options.backend, compiler, version, flags, native_target(compiler, flags))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CodegenError(f"cannot create the cache folder {folder} ({e}); set CASADI_HRI_CACHE") from None
    if not force and (artifact := read_artifact(folder, key)) is not None:
        return artifact, False
    try:
        with _locked(folder / f"{key}.lock"):
            if not force and (artifact := read_artifact(folder, key)) is not None:
                return artifact, False  # built by another process while we waited
            _remove_orphans(folder, key)
            return _build(problem, options, folder, key, compiler, version, flags, progress), True
    except OSError as e:
        raise CodegenError(
            f"cannot use the cache folder {folder}: {e.strerror or e}"
            f"{f' ({e.filename})' if e.filename else ''}; set CASADI_HRI_CACHE to a writable folder"
        ) from None


def _build(
    problem: Problem,
    options: SolverOptions,
    folder: Path,
    key: str,
    compiler: str,
    version: str,
    flags: tuple[str, ...],
    progress: Callable[[str], None] | None,
) -> Artifact:
    """Generate and compile the solver of ``key`` into ``folder`` (under its lock) and write its metadata."""
    _report(progress, f"building compiled solver ({options.backend}, {compiler} {' '.join(flags)}), key {key[:12]}...")
    with tempfile.TemporaryDirectory(dir=folder, prefix=f"{_BUILD_PREFIX}{key}-") as tmp:
        start = time.perf_counter()
        name = f"hri_{key[:16]}"
        c_file = generate_c(problem, options, Path(tmp), name, key)
        generate_time = time.perf_counter() - start
        with open(c_file) as f:
            c_lines = sum(1 for _ in f)
        _report(progress, f"  generated {c_lines} lines of C in {generate_time:.1f} s; compiling...")
        tmp_so = Path(tmp) / f"{name}.so"
        compile_time = _compile(compiler, flags, c_file, tmp_so, progress)
        if not tmp_so.is_file() or not _inspect(tmp_so, key)[1]:
            raise CodegenError(
                f"{compiler} {' '.join(flags)} exited 0 but made no loadable shared object exporting "
                f"{KEY_SYMBOL}(); check --compiler and --flags, or use --no-codegen"
            )
        so = folder / f"{key}.so"
        os.replace(tmp_so, so)
    artifact = Artifact(
        key=key,
        path=str(so),
        backend=options.backend,
        compiler=compiler,
        compiler_version=version,
        flags=flags,
        casadi_version=ca.__version__,
        sha256=_inspect(so, key)[0],
        size=so.stat().st_size,
        c_lines=c_lines,
        generate_time=generate_time,
        compile_time=compile_time,
    )
    storage.atomic_write(folder / f"{key}.json", json.dumps(asdict(artifact), indent=1))
    _report(progress, f"  compiled in {compile_time:.1f} s: {so} ({artifact.size / 1e6:.2f} MB)")
    return artifact


def load_nlpsol(problem: Problem, options: SolverOptions, artifact: Artifact) -> ca.Function:
    """The solver Function of a compiled artifact."""
    try:
        return ca.nlpsol("window", options.backend, artifact.path, compiled_options(problem, options))
    except RuntimeError as e:
        raise CodegenError(f"cannot load compiled solver {artifact.path}: {str(e).splitlines()[-1]}") from None


def compiled_nlpsol(problem: Problem, options: SolverOptions, **kw) -> ca.Function:
    """A compiled solver for ``problem``: from the cache, or generated, compiled and cached on first use.

    An artifact that fails to load is rebuilt once. ``kw``: the keyword arguments of :func:`build_artifact` (flags,
    compiler, cache_dir, progress).

    Raises:
        CodegenError: no compiler, the compiler failed, or the rebuilt artifact does not load.
    """
    return compiled_library(problem, options, **kw)[0]


def compiled_library(problem: Problem, options: SolverOptions, **kw) -> tuple[ca.Function, Artifact]:
    """:func:`compiled_nlpsol` and the artifact it was loaded from (its helpers: ``WindowSolver(library=...)``)."""
    artifact, built = build_artifact(problem, options, **kw)
    try:
        return load_nlpsol(problem, options, artifact), artifact
    except CodegenError:
        if built:
            raise
    artifact, _ = build_artifact(problem, options, **kw, force=True)
    return load_nlpsol(problem, options, artifact), artifact


def _report(progress: Callable[[str], None] | None, message: str) -> None:
    """One line of a build's progress: to the ``casadi_hri.core.codegen`` logger (INFO) and to ``progress``."""
    LOG.info(message.strip())
    if progress is not None:
        progress(message)
