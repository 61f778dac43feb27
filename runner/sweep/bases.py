"""The base scenarios of a sweep: what identifies each one, and the file its cases load.

A TOML scenario travels with its cases as text, so that editing the file mid-sweep does not
change the cases already sent. An SSP system cannot travel as text: an ``.ssp`` archive holds
its FMUs. It is unpacked once, with the checks of any archive, into the sweep's output folder
(``OUT/ssp/<stem>-<hash>/``), and every case loads the ``SystemStructure.ssd`` there: one copy
that every worker sees (the output folder is shared, as for the FMUs), no archive unpacked per
case, and an archive changed mid-sweep does not reach the cases already sent (its new bytes are
a new folder, and new case ids). An ``.ssd`` file is read where it is, with its resources next to
it, as a TOML scenario's FMUs are.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from runner.errors import InputError
from runner.system.fmu_archive import OWNER_FILE, UnsafeArchiveError, extract_fmu
from runner.system.scenario import is_ssp
from runner.system.ssp_import import SSD_NAME, read_ssp

#: The sweep output folder's subfolder of unpacked SSP archives.
SSP_FOLDER = "ssp"


@dataclass(frozen=True)
class Base:
    """One base scenario of a sweep.

    Attributes
    ----------
    path
        The scenario as the sweep file names it (resolved).
    text
        The TOML text its cases carry; ``""`` for an SSP system (its cases load ``load_from``).
    sha256
        What its cases run, hashed for their ids: the TOML text, the archive's bytes, or an
        ``.ssd``'s system as read (parameter values of its ``.ssv`` files included).
    load_from
        The file its cases load, when not ``path`` itself (an archive's unpacked SSD).
    """

    path: Path
    text: str
    sha256: str
    load_from: Path | None = None


def read_base(path: Path, out_dir: Path) -> Base:
    """Identify a base scenario; nothing is written (see :func:`unpack_ssp` for that).

    Parameters
    ----------
    path
        The base scenario: a TOML file, an ``.ssp`` archive or an ``.ssd`` file.
    out_dir
        The sweep's output folder, where an archive's unpacked copy goes.

    Raises
    ------
    InputError
        The file cannot be read (or, for an ``.ssd``, is not a system robocosim runs).
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".ssp":
            with open(path, "rb") as f:
                sha = hashlib.file_digest(f, "sha256").hexdigest()
            folder = Path(out_dir) / SSP_FOLDER / f"{path.stem}-{sha[:12]}"
            return Base(path, "", sha, folder / SSD_NAME)
        if is_ssp(path):
            data, text = read_ssp(path)
            doc = json.dumps({"ssd": text, "system": data}, sort_keys=True, default=str)
            return Base(path, "", hashlib.sha256(doc.encode()).hexdigest())
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the base scenario: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: a base scenario must be a TOML scenario (UTF-8 text), an "
                         ".ssp archive or an .ssd file") from None
    return Base(path, text, hashlib.sha256(text.encode()).hexdigest())


def unpack_ssp(archive: Path, ssd: Path) -> Path:
    """Unpack ``archive`` so that ``ssd`` is its ``SystemStructure.ssd``; kept if already there.

    The archive is checked and unpacked as :func:`runner.system.ssp_import.read_ssp` does it,
    then moved into place whole (a folder half written by a killed sweep is never used).

    Raises
    ------
    InputError
        The archive is unsafe or has no ``SystemStructure.ssd``.
    """
    dest = Path(ssd).parent
    if (dest / SSD_NAME).is_file():
        return dest
    try:
        root = extract_fmu(archive, prefix="robocosim-ssp-", required=SSD_NAME, kind="SSP")
    except UnsafeArchiveError as exc:
        raise InputError(f"{archive}: {exc}") from None
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.part")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(root, tmp, ignore=shutil.ignore_patterns(OWNER_FILE))
        with contextlib.suppress(FileExistsError, OSError):  # another client got there first
            os.replace(tmp, dest)
    finally:
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(tmp, ignore_errors=True)
    if not (dest / SSD_NAME).is_file():
        raise InputError(f"{dest}: cannot unpack {archive} there")
    return dest


def uses_fmu_folder(scenarios: list[Path]) -> bool:
    """Whether any base scenario names FMUs from an FMU folder (SSP systems hold theirs)."""
    return any(not is_ssp(s) for s in scenarios)
