"""Optional compilation of the simulation's CasADi functions to C, cached on disk.

CasADi can compile ("JIT") the functions CVODES calls: the right-hand side, its Jacobian
and the rest. Measured on the paper's run this cuts the time inside CVODES by about a
quarter, but a compilation costs about half a second, more than one run saves, so it is
off by default (``Simulator(..., jit=True)``, ``apfc simulate --jit``).

CasADi writes the C file into the current folder and compiles it anew for every
integrator. Here every build happens in a private temporary folder, and the compiler is
called through a small wrapper script that keeps each object and library in
``~/.cache/apfc/jit`` under the SHA-256 of its inputs (the C source, or the object) and
flags: the same model and controller compile once per machine, whatever the process.
Without a C compiler, or when compilation fails, the functions run on CasADi's virtual
machine and one line says so.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["compiler", "options", "building", "warn"]

_WRAPPER = r"""#!/bin/sh
# Written by apfc (apfc/jit.py); safe to delete. Runs the C compiler below with a cache of
# its outputs keyed by its flags and the contents of its input files.
CC='{cc}'
CACHE='{cache}'
out=""; prev=""; flags=""; files=""
for a in "$@"; do
  if [ "$prev" = "-o" ]; then out="$a"
  elif [ "$a" != "-o" ]; then
    if [ -f "$a" ]; then files="$files $a"; else flags="$flags $a"; fi
  fi
  prev="$a"
done
if command -v sha256sum >/dev/null 2>&1; then H="sha256sum"
elif command -v shasum >/dev/null 2>&1; then H="shasum -a 256"
else exec "$CC" "$@"; fi
key=$( {{ printf '%s|%s\n' "$CC" "$flags"; for f in $files; do cat "$f"; done; }} | $H | cut -c1-40)
if [ -n "$out" ] && [ -f "$CACHE/$key" ]; then cp "$CACHE/$key" "$out"; exit 0; fi
# at most 30 s a call (a hung compiler must not hang a run), its messages in the cache's log
if command -v timeout >/dev/null 2>&1; then T="timeout 30"; else T=""; fi
mkdir -p "$CACHE"
$T "$CC" "$@" 2>>"$CACHE/compiler.log" || exit $?
if [ -n "$out" ]; then mkdir -p "$CACHE" && cp "$out" "$CACHE/$key.$$" && mv "$CACHE/$key.$$" "$CACHE/$key"; fi
"""
_state: dict = {}


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc, gcc or clang on PATH), or None."""
    for name in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(name)
        if path:
            return path
    return None


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "apfc" / "jit"


def _workdir() -> Path:
    """This process's build folder (removed at exit), with the compiler wrapper in it."""
    if "dir" not in _state:
        from apfc.files import reap

        cc = compiler()
        if cc is None:  # options() asks first; a compiler gone since is a failed compilation
            raise RuntimeError("no C compiler found: set CC or install cc, gcc or clang")
        reap(tempfile.gettempdir(), "apfc-jit-")  # the build folders of killed processes
        work = Path(tempfile.mkdtemp(prefix=f"apfc-jit-{os.getpid()}-"))
        atexit.register(shutil.rmtree, work, True)
        text = _WRAPPER.format(cc=cc.replace("'", ""), cache=str(_cache_dir()).replace("'", ""))
        wrapper = work / f"cc-{hashlib.sha256(text.encode()).hexdigest()[:12]}.sh"
        wrapper.write_text(text)
        wrapper.chmod(0o755)
        _state.update(dir=work, wrapper=wrapper)
    return _state["dir"]


def options(name: str) -> dict | None:
    """CasADi options that compile a Function (or an integrator's functions) named
    ``name``, or None without a C compiler. Build it inside ``building()``."""
    if compiler() is None:
        return None
    work = _workdir()
    # the build folder is removed at exit; CasADi's own clean-up would run after that
    return {"jit": True, "compiler": "shell", "jit_name": name, "jit_temp_suffix": False, "jit_cleanup": False,
            "jit_options": {"compiler": str(_state["wrapper"]), "linker": str(_state["wrapper"]),
                            "flags": ["-O2"], "directory": f"{work}/", "cleanup": False}}


@contextlib.contextmanager
def building():
    """Build CasADi functions in this process's build folder (CasADi writes its C files
    into the current folder)."""
    here = os.getcwd()
    os.chdir(_workdir())
    try:
        yield
    finally:
        os.chdir(here)


def warn(reason: str) -> None:
    """One line on stderr, once per process: JIT was asked for but is not used."""
    if not _state.get("warned"):
        if reason.startswith("compilation failed"):
            reason = f"compilation failed; the compiler's messages are in {_cache_dir() / 'compiler.log'}"
        print(f"apfc: JIT compilation not used ({reason}); CasADi's virtual machine runs instead",
              file=sys.stderr)
        _state["warned"] = True
