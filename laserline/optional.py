"""Lazy imports of optional dependencies, with an error that says how to fix the usual failure."""

from __future__ import annotations

from .errors import LaserlineError


def import_open3d():
    """Return the open3d module, or raise a LaserlineError naming the missing system library."""
    try:
        import open3d
    except OSError as exc:  # the wheel links libusb-1.0 at import time
        raise LaserlineError(
            f"open3d could not be loaded ({exc}). Its wheel needs the system library libusb-1.0: "
            "install it with `apt-get install libusb-1.0-0` (Debian/Ubuntu)."
        ) from exc
    except ImportError as exc:
        raise LaserlineError(f"open3d is not installed ({exc}): `pip install open3d`") from exc
    return open3d


def import_optional(module: str, extra: str):
    """Return the module, or raise a LaserlineError naming the extra that installs it
    (``pip install 'laserline[extra]'``)."""
    from importlib import import_module

    try:
        return import_module(module)
    except ImportError as exc:
        raise LaserlineError(f"{module} is not installed ({exc}): pip install 'laserline[{extra}]'") from None
