"""The kernel cache: where generated kernels live, what names them, and how it is kept small.

A generated kernel (``k_<key>.py``, the lane kernels ``kl_<key>.py``) and the machine code
numba caches beside it (``__pycache__/k_<key>.*``) form one *entry*; so do a derived SymPy
system (``sys_<key>.py``) and its record (``sysmeta_<key>.json``).

**The key** digests what the machine code depends on, and nothing else: the generated
source, every hook's name and the source of the module that defines it, the sources of the
modules those modules import from this package, transitively (:func:`reach`), and the numba
and Python versions. An edit of the CLI or of an analysis module therefore leaves every
kernel valid; an edit of a helper that a hook calls (say ``networks/rbf.py``) renames every
kernel that reaches it. numba's own cache checks only the file of the function it compiles,
not those of its callees, which is why the key is ours.

**Eviction.** After a new entry is written, the least recently used entries are removed
until the cache holds at most ``$UNDERACT_CACHE_MAX_MB`` megabytes (default 512); an entry
used in the last minute is never removed, so a kernel another process has just built
stays. ``underact cache`` shows the size, ``underact cache --clear`` empties it.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import inspect
import os
import shutil
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

__all__ = ["cache_dir", "reach", "reach_digest", "entries", "clear_cache",
           "evict", "touch", "max_bytes", "CacheEntry"]

_PACKAGE = __name__.split(".")[0]  # "underact"
_DIGESTS: dict[str, str] = {}
_REACH: dict[str, frozenset] = {}
DEFAULT_MAX_MB = 512.0
RECENT_S = 60.0  # an entry used this recently is never evicted


def cache_dir() -> Path:
    """Where generated kernels live: $UNDERACT_CACHE_DIR, else $XDG_CACHE_HOME/underact, else
    ~/.cache/underact (a temporary directory, with a warning, if none is writable)."""
    env = os.environ.get("UNDERACT_CACHE_DIR")
    if env:
        base = Path(env)
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "underact"
    d = base / "kernels"
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return d
    except OSError:
        tmp = Path(tempfile.gettempdir()) / f"underact-kernels-{os.getuid()}"
        tmp.mkdir(parents=True, exist_ok=True)
        warnings.warn(f"underact: cannot write the kernel cache in {d}; using {tmp} (set "
                      f"UNDERACT_CACHE_DIR)", RuntimeWarning, stacklevel=3)
        return tmp


# --- the key --------------------------------------------------------------------------------
def file_digest(path: str) -> str:
    """SHA-256 of a file's bytes, once per process ("unreadable" where it cannot be read)."""
    if path not in _DIGESTS:
        try:
            _DIGESTS[path] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        except OSError:
            _DIGESTS[path] = "unreadable"
    return _DIGESTS[path]


def _in_package(name: str | None) -> bool:
    return bool(name) and (name == _PACKAGE or name.startswith(_PACKAGE + "."))


def _imported(mod_name: str) -> set[str]:
    """The modules of this package that module ``mod_name``'s source imports from, each
    resolved to where the imported names are defined (a re-export through a package's
    ``__init__`` leads to the submodule that defines the name)."""
    mod = sys.modules.get(mod_name)
    path = getattr(mod, "__file__", None)
    if mod is None or not path or not os.path.exists(path):
        return set()
    tree = ast.parse(Path(path).read_bytes())
    pkg = mod.__name__ if hasattr(mod, "__path__") else mod.__name__.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if _in_package(a.name)}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.rsplit(".", node.level - 1)[0] if node.level > 1 else pkg
                src = f"{base}.{node.module}" if node.module else base
            else:
                src = node.module or ""
            if not _in_package(src):
                continue
            try:
                smod = importlib.import_module(src)
            except ImportError:
                continue
            for a in node.names:
                obj = getattr(smod, a.name, None)
                if inspect.ismodule(obj):
                    out.add(obj.__name__)
                elif _in_package(getattr(obj, "__module__", None)):
                    out.add(obj.__module__)
                else:  # a constant (or a name the module defines itself): its module
                    out.add(src)
    return {m for m in out if m != mod_name}


def reach(module_names) -> frozenset:
    """``module_names`` and every module of this package that they import, transitively
    (:func:`_imported`): the modules whose source can change a compiled hook."""
    key = "\0".join(sorted(set(module_names)))
    if key not in _REACH:
        seen: set[str] = set()
        todo = list(set(module_names))
        while todo:
            m = todo.pop()
            if m in seen:
                continue
            seen.add(m)
            todo.extend(_imported(m) - seen)
        _REACH[key] = frozenset(seen)
    return _REACH[key]


def _module_digest(name: str) -> str:
    mod = sys.modules.get(name)
    path = getattr(mod, "__file__", None)
    return file_digest(path) if path else "no-file"


def reach_digest(module_names) -> str:
    """Digest of the sources of :func:`reach` (``module_names``), by module name."""
    h = hashlib.sha256()
    for m in sorted(reach(module_names)):
        h.update(f"{m}:{_module_digest(m)}\0".encode())
    return h.hexdigest()


def hook_digest(dispatcher) -> str:
    """Digest of a compiled hook's own code where it has no source file (made by exec)."""
    f = dispatcher.py_func
    code = f.__code__
    return hashlib.sha256(code.co_code + repr(code.co_consts).encode()).hexdigest()


def hook_module(dispatcher) -> str | None:
    """The module defining a compiled hook, where its source is a file; else None."""
    f = dispatcher.py_func
    try:
        path = inspect.getsourcefile(f)
    except TypeError:
        path = None
    return f.__module__ if path and os.path.exists(path) and f.__module__ in sys.modules \
        else None


# --- entries, size, eviction ----------------------------------------------------------------
@dataclass(frozen=True)
class CacheEntry:
    """One cache entry: its name (``k_<key>``, ``kl_<key>``, ``sys_<key>``), files and use."""

    name: str
    files: tuple[Path, ...]
    size: int
    last_used: float  # seconds since the epoch: the newest modification time of its files


def _entry_name(p: Path) -> str | None:
    n = p.name
    if n.startswith("sysmeta_"):
        return "sys_" + n[len("sysmeta_"):].split(".")[0]
    for pre in ("kl_", "k_", "sys_"):
        if n.startswith(pre):
            return pre + n[len(pre):].split(".")[0]
    return None


def entries(directory: Path | None = None) -> list[CacheEntry]:
    """The cache's entries, least recently used first."""
    d = cache_dir() if directory is None else Path(directory)
    groups: dict[str, list[Path]] = {}
    for p in list(d.glob("*")) + list((d / "__pycache__").glob("*")):
        name = _entry_name(p) if p.is_file() else None
        if name is not None:
            groups.setdefault(name, []).append(p)
    out = []
    for name, files in groups.items():
        st = [f.stat() for f in files if f.exists()]
        out.append(CacheEntry(name, tuple(sorted(files)), sum(s.st_size for s in st),
                              max((s.st_mtime for s in st), default=0.0)))
    return sorted(out, key=lambda e: e.last_used)


def max_bytes() -> float:
    """The cache's size limit from ``$UNDERACT_CACHE_MAX_MB`` (default 512 MB)."""
    from ..errors import ConfigError

    raw = os.environ.get("UNDERACT_CACHE_MAX_MB", str(DEFAULT_MAX_MB))
    try:
        mb = float(raw)
    except ValueError:
        mb = float("nan")
    if not mb > 0 or mb == float("inf"):
        raise ConfigError(f"UNDERACT_CACHE_MAX_MB = {raw!r}: must be a positive number of "
                          f"megabytes")
    return mb * 1e6


def _remove(e: CacheEntry) -> None:
    for f in e.files:
        try:
            f.unlink()
        except OSError:
            pass


def evict(limit: float | None = None, directory: Path | None = None,
          now: float | None = None) -> list[str]:
    """Remove the least recently used entries until the cache holds at most ``limit`` bytes
    (default :func:`max_bytes`), never one used in the last :data:`RECENT_S` seconds.
    Returns the names removed."""
    limit = max_bytes() if limit is None else limit
    now = time.time() if now is None else now
    es = entries(directory)
    total = sum(e.size for e in es)
    removed = []
    for e in es:  # oldest first
        if total <= limit:
            break
        if now - e.last_used < RECENT_S:
            continue
        _remove(e)
        total -= e.size
        removed.append(e.name)
    return removed


def touch(path: Path) -> None:
    """Mark an entry used (its source file's modification time: the eviction's clock)."""
    try:
        os.utime(path)
    except OSError:
        pass


def clear_cache(directory: Path | None = None) -> tuple[int, int]:
    """Remove every entry; returns (entries removed, bytes freed)."""
    d = cache_dir() if directory is None else Path(directory)
    es = entries(d)
    for e in es:
        _remove(e)
    pc = d / "__pycache__"
    if pc.is_dir() and not any(pc.iterdir()):
        shutil.rmtree(pc, ignore_errors=True)
    return len(es), sum(e.size for e in es)
