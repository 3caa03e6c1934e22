"""The one output policy of every ``mecjax`` command, the library functions that write files, and the experiment scripts.

A command names the files it will write before it does any work, and this
module holds it to them:

* **Only its own files.** A command writes exactly the files it names and
  nothing else; it never deletes or empties a folder, and files beside its
  outputs (the input recording, notes, other results) are never touched.
* **``--overwrite`` replaces those files and nothing else.** Without it, a
  named output that already exists stops the command before any work
  (exit status 2, nothing written).
* **Never an input.** An output path that is one of the command's input
  files is refused (exit status 2), with or without ``--overwrite``.
* **Checked first.** The destination folders are created (with the usual
  permissions) and a write is tried in each before the work starts, so an
  unwritable place fails at once, naming the path the user gave.
* **Atomic.** Every output is written under a temporary name in a hidden
  staging folder beside its destination and renamed into place
  (``os.replace``) only when the whole command has succeeded. A failure or a
  crash leaves each output either as it was or completely new; the folders
  the command created are removed again if it fails.

Usage::

    with Outputs([out / "result.json", out / "fit.png"], overwrite=args.overwrite,
                 inputs=args.recordings) as outputs:
        write_json(outputs.path(out / "result.json"), result)
        ...
    # all written files are in place here; outputs.written lists them
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


class UsageError(ValueError):
    """A command line that cannot be carried out as given (exit status 2): an output
    that would replace an input, a folder where a file is expected, ..."""


class OutputExistsError(FileExistsError):
    """A named output exists and ``--overwrite`` was not given (exit status 2)."""


def _show(path: Path) -> str:
    return repr(str(path))


def _strerror(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


class Outputs:
    """The files one command writes: checked before the work, committed atomically after it.

    Args:
        targets: the output file paths (``str`` or :class:`~pathlib.Path`), as
            the user would read them (relative paths are kept relative in
            messages). Their folders are created when missing.
        overwrite: replace targets that exist (``--overwrite``); without it an
            existing target is an :class:`OutputExistsError`.
        inputs: the command's input files; a target that is one of them is a
            :class:`UsageError`.
        flag: the option that named the outputs, for messages (``"--out"``).

    Use it as a context manager: entering runs :meth:`check`; leaving
    normally runs :meth:`commit`, leaving by an exception runs
    :meth:`discard` (nothing of the outputs is left).
    """

    def __init__(self, targets, *, overwrite: bool = False, inputs=(), flag: str = "--out"):
        self.targets = [Path(t) for t in targets]
        if len(set(map(os.path.abspath, self.targets))) != len(self.targets):
            raise ValueError("Outputs: the same target is named twice")
        self.overwrite = bool(overwrite)
        self.inputs = [Path(p) for p in inputs if p is not None]
        self.flag = flag
        self.written: list[Path] = []
        self._staging: dict[str, Path] = {}  # destination folder (abspath) -> its staging folder
        self._created: list[Path] = []  # folders this command created, deepest last
        self._checked = False

    # -- before the work -------------------------------------------------
    def check(self) -> "Outputs":
        """Refuse what cannot be done, create the destination folders and try a write in each.

        Returns:
            ``self``.

        Raises:
            UsageError: a target is an input file, or a folder; a destination
                folder's path runs through a file.
            OutputExistsError: a target exists and ``overwrite`` is false.
            PermissionError, OSError: a destination folder cannot be created
                or written (the message names the path as given).
        """
        inputs = {}
        for p in self.inputs:
            if p.exists():
                inputs[os.path.realpath(p)] = p
        for t in self.targets:
            real = os.path.realpath(t)
            if real in inputs:
                raise UsageError(
                    f"{self.flag}: the output {_show(t)} is the input {_show(inputs[real])}; "
                    "choose another output path (inputs are never replaced)"
                )
            if t.is_dir():
                raise UsageError(f"{self.flag}: the output {_show(t)} is a folder; expected a file path there")
            if (t.exists() or t.is_symlink()) and not self.overwrite:
                raise OutputExistsError(
                    f"{_show(t)} exists; pass --overwrite to replace it "
                    "(only this command's own output files are replaced)"
                )
        try:
            for folder in dict.fromkeys(t.parent for t in self.targets):
                self._prepare_folder(folder)
        except BaseException:
            self.discard()
            raise
        self._checked = True
        return self

    def _prepare_folder(self, folder: Path) -> None:
        missing = []
        probe = folder
        while not probe.exists():
            missing.append(probe)
            if probe.parent == probe:
                break
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            if probe == folder:
                raise UsageError(f"{self.flag}: {_show(folder)} is a file; expected a folder there")
            raise UsageError(f"{self.flag}: {_show(probe)} is a file, so {_show(folder)} cannot be a folder")
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                raise type(exc)(exc.errno, f"{self.flag}: cannot create the folder {_show(d)} ({_strerror(exc)})") from None
            self._created.append(d)
        try:
            staging = Path(tempfile.mkdtemp(prefix=".mecjax-partial-", dir=folder))
        except OSError as exc:
            raise type(exc)(exc.errno, f"{self.flag}: cannot write into {_show(folder)} ({_strerror(exc)})") from None
        self._staging[os.path.abspath(folder)] = staging

    # -- during the work -------------------------------------------------
    def path(self, target) -> Path:
        """Where to write ``target`` now: a file in the staging folder, renamed to ``target`` by :meth:`commit`.

        Args:
            target: one of the targets.

        Returns:
            The temporary path (its folder exists).
        """
        if not self._checked:
            raise RuntimeError("Outputs.path before Outputs.check")
        target = Path(target)
        if os.path.abspath(target) not in {os.path.abspath(t) for t in self.targets}:
            raise ValueError(f"Outputs.path: {_show(target)} is not one of the named outputs")
        return self._staging[os.path.abspath(target.parent)] / target.name

    # -- after the work --------------------------------------------------
    def commit(self) -> list[Path]:
        """Rename every staged file into place (each rename atomic) and remove the staging folders.

        Returns:
            The targets written, in the order they were named (targets that
            were never written are left as they were).

        Raises:
            OutputExistsError: a target appeared during the work and
                ``overwrite`` is false (nothing is replaced then).
        """
        staged = [(self.path(t), t) for t in self.targets]
        staged = [(src, t) for src, t in staged if src.exists()]
        if not self.overwrite:
            for _, t in staged:
                if t.exists():
                    self.discard()
                    raise OutputExistsError(f"{_show(t)} appeared while this command ran; not replacing it")
        for src, t in staged:
            os.replace(src, t)
            self.written.append(t)
        for staging in self._staging.values():
            shutil.rmtree(staging, ignore_errors=True)
        self._staging.clear()
        return list(self.written)

    def discard(self) -> None:
        """Remove the staging folders and the (now empty) folders this command created."""
        for staging in self._staging.values():
            shutil.rmtree(staging, ignore_errors=True)
        self._staging.clear()
        for d in reversed(self._created):
            try:
                d.rmdir()
            except OSError:
                pass  # not empty: something else wrote there meanwhile; keep it
        self._created.clear()

    def __enter__(self) -> "Outputs":
        return self.check()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


def in_folder(folder, names) -> list[Path]:
    """The targets ``folder / name`` for each name (a name may hold a sub-folder, ``"ls/result.json"``)."""
    folder = Path(folder)
    return [folder / n for n in names]
