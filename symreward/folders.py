"""Output folders made before the work they hold, so that one that cannot exist is refused
before anything is trained or computed (``--save``, ``--latex``, ``--figures``,
``--tensorboard``)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["make_folder"]


def make_folder(directory: str | Path, name: str) -> Path:
    """Create the folder ``directory`` with its parents; returns it as a Path.

    Raises:
        ValueError: ``directory`` is a file, or cannot be created; the message starts with
            ``name`` (the option or argument it came from).
    """
    path = Path(directory)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{name} {directory}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{name} {directory}: cannot create the folder "
                         f"({exc.strerror or exc})") from None
    return path
