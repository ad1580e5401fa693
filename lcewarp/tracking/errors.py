"""Errors of the tracker, and the import of its optional imaging dependencies (``lcewarp[track]``)."""

from __future__ import annotations


class MissingTrackDependency(ImportError):
    """scikit-image or imageio is not installed (optional extra ``lcewarp[track]``)."""


class TrackingInputError(ValueError):
    """Bad input to the tracker: unreadable source, inconsistent frames, ROI outside the frame."""


def require(module: str):
    """Import an optional dependency of the ``track`` extra, with an actionable message."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise MissingTrackDependency(
            f"'{module}' is needed for tracking videos; install it with: pip install lcewarp[track]"
        ) from err
