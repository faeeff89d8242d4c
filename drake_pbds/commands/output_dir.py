"""Output folders and files of the commands, checked before anything runs.

Every command checks its output folder first (:class:`OutputDir`), writes
its files into a temporary folder beside it and moves them in only once all
of them exist; an output file given on the command line is checked first
too (:func:`check_output_file`) and written at the end (:func:`write_file`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from drake_pbds.scenario.errors import UserError


def _probe_writable(folder: Path, what: str) -> None:
    try:
        probe = tempfile.mkdtemp(prefix=".drake-pbds-probe-", dir=folder)
    except OSError as err:
        raise UserError(f"{what}: cannot write in {folder}: {err.strerror or err}") from None
    os.rmdir(probe)


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute()
    while not p.exists():
        p = p.parent
    return p


class OutputDir:
    """An output folder that is checked up front and filled atomically.

    ``OutputDir(path)`` raises UserError unless the folder exists and is
    writable, or can be created. ``stage()`` gives a temporary folder on the
    same file system; ``commit()`` creates the folder and moves the staged
    files into it (replacing files of the same names); ``discard()`` drops
    them.
    """

    def __init__(self, path, option: str = "--out"):
        self.path = Path(path)
        self.option = option
        what = f"{option} {path}"
        if self.path.exists():
            if not self.path.is_dir():
                raise UserError(f"{what}: exists and is not a folder")
            self._base = self.path
        else:
            base = _existing_ancestor(self.path)
            if not base.is_dir():
                raise UserError(f"{what}: cannot create the folder: {base} is not a folder")
            self._base = base
        _probe_writable(self._base, what)
        self._stage: Path | None = None

    def stage(self) -> Path:
        if self._stage is None:
            self._stage = Path(tempfile.mkdtemp(prefix=".drake-pbds-", dir=self._base))
        return self._stage

    def commit(self) -> list[Path]:
        stage = self.stage()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            moved = []
            for f in sorted(stage.iterdir()):
                target = self.path / f.name
                os.replace(f, target)
                moved.append(target)
        except OSError as err:
            self.discard()
            raise UserError(f"{self.option} {self.path}: cannot write: {err}") from None
        shutil.rmtree(stage, ignore_errors=True)
        self._stage = None
        return moved

    def discard(self) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None

    def fill(self, write) -> list[Path]:
        """``write(stage)`` then :meth:`commit` (the moved files); on any
        error or interruption, :meth:`discard` and re-raise."""
        try:
            write(self.stage())
        except BaseException:
            self.discard()
            raise
        return self.commit()

    def wrote(self, files: list[Path]) -> str:
        """The line that says what :meth:`commit` moved in."""
        return f"wrote {len(files)} files to {self.path}/: " + ", ".join(p.name for p in files)


def check_output_file(path: str, option: str) -> Path | None:
    """An output file given on the command line ('-' is stdout); its folder
    is created when the file is written (:func:`write_file`)."""
    if path == "-":
        return None
    p = Path(path)
    if p.is_dir():
        raise UserError(f"{option} {path}: is a folder")
    base = _existing_ancestor(p.absolute().parent)
    if not base.is_dir():
        raise UserError(f"{option} {path}: cannot create its folder: {base} is not a folder")
    _probe_writable(base, f"{option} {path}")
    return p


def write_file(p: Path, text: str, option: str) -> None:
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    except OSError as err:
        raise UserError(f"{option} {p}: cannot write: {err}") from None
