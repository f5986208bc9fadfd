"""The command line's output paths: each file output option takes a new name or a regular file with its format's
extension, each folder a new name or a folder, checked before any work is done (the writers check again:
:mod:`flexsat.common.io`)."""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["output_file", "output_folder", "check_outputs", "rrd_path"]


def output_file(*suffixes: str) -> Callable[[str], str]:
    """The argparse type of a file output option: a name ending in one of ``suffixes`` (its format's own: a
    ``--plot`` is a ``.png``, never the user's ``scenario.toml``) that is a new name or a regular file
    (:func:`flexsat.common.io.output_problem`: never a FIFO, device, socket, folder or symbolic link), checked
    before any work is done.

    >>> output_file(".png")("bode.png")
    'bode.png'
    """
    allowed = " or ".join(suffixes)

    def parse(text: str) -> str:
        from ..common.io import output_problem

        if not text.strip() or Path(text).suffix not in suffixes:
            raise argparse.ArgumentTypeError(f"{text!r}: give a file name ending in {allowed}")
        problem = output_problem(text)
        if problem:
            raise argparse.ArgumentTypeError(f"{text!r} {problem} (ending in {allowed})")
        return text

    return parse


def output_folder(text: str) -> str:
    """The argparse type of a folder output option (``--out``): a new name or a folder (never a link, a file, a
    FIFO, a device or a socket), checked before any work is done; the files written in it are checked by
    :func:`check_outputs`."""
    from ..common.io import output_problem

    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: give a folder name")
    problem = output_problem(text, folder=True)
    if problem:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return text


def check_outputs(option: str, folder: str | os.PathLike, names) -> None:
    """Refuse (a ``ValueError`` naming the option) an output folder where one of the files ``names`` the command
    writes in it exists as anything but a regular file (:func:`flexsat.common.io.output_problem`), before any work
    is done; a folder on a name's way must be a folder."""
    from ..common.io import output_problem

    for name in names:
        path = Path(folder)
        for part in Path(name).parts[:-1]:
            path = path / part
            problem = output_problem(path, folder=True)
            if problem:
                raise ValueError(f"{option} {folder}: {path} {problem}")
        problem = output_problem(path / Path(name).name)
        if problem:
            raise ValueError(f"{option} {folder}: {path / Path(name).name} {problem}")


#: A recording path (``--rerun``): a new name or a regular file ending in .rrd.
rrd_path = output_file(".rrd")
