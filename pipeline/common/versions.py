"""Versions of Python and of the packages a result depends on: every run writes them beside its output."""

from __future__ import annotations

import platform
import sys

PACKAGES = ("claysculpt", "numpy", "scipy", "torch", "taichi", "open3d-cpu", "open3d", "open_clip_torch",
            "pandas", "krippendorff", "streamlit", "pyrender", "scikit-image")


def package_versions() -> dict[str, str]:
    """Versions of Python and the packages a result depends on (those importable here)."""
    from importlib import metadata

    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out
