"""Taichi's runtime, started once per process with a project-local offline kernel cache.

``ensure_taichi(arch)`` is the only place that calls ``ti.init``. The cache folder is
``<repo>/.taichi_cache`` (listed in .gitignore), or ``$CLAYSCULPT_TAICHI_CACHE`` when set, so a
second process loads compiled kernels instead of compiling them again.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

from pipeline.common.errors import InputError

CACHE_ENV = "CLAYSCULPT_TAICHI_CACHE"
ARCHES = ("cpu", "cuda", "vulkan", "metal", "gpu")
_REPO_ROOT = Path(__file__).resolve().parents[2]
# no version banner on stdout when taichi is imported (set before any import of taichi; see mpm.py)
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

_lock = threading.Lock()
_state: dict = {"arch": None}


def cache_dir() -> Path:
    """Folder of Taichi's offline kernel cache for this process."""
    return Path(os.environ.get(CACHE_ENV) or (_REPO_ROOT / ".taichi_cache"))


THREADS_ENV = "CLAYSCULPT_TAICHI_THREADS"  # CPU threads of the Taichi runtime (default: all cores)


def ensure_taichi(arch: str = "cpu"):
    """Start Taichi once (``arch`` one of ARCHES) and return the ``taichi`` module.

    A later call asking for another arch than the running one is refused: Taichi has one runtime
    per process.
    """
    if arch not in ARCHES:
        raise InputError(f"unknown Taichi arch. Available: {', '.join(ARCHES)}", field="arch", value=arch)
    with _lock:
        import taichi as ti

        if _state["arch"] is None:
            path = cache_dir()
            path.mkdir(parents=True, exist_ok=True)
            extra = {}
            threads = os.environ.get(THREADS_ENV)
            if threads:  # e.g. one thread per trial when several trials share the cores
                extra["cpu_max_num_threads"] = max(1, int(threads))
            ti.init(arch=getattr(ti, arch), offline_cache=True, offline_cache_file_path=str(path),
                    default_fp=ti.f32, log_level=ti.WARN, random_seed=0, **extra)
            _state["arch"] = arch
        elif _state["arch"] != arch:
            raise InputError(f"Taichi already runs on '{_state['arch']}' in this process", field="arch", value=arch)
        return ti
