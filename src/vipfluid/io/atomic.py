"""Atomic writes: a file appears whole or not at all (a temporary name beside it, then a rename).
A leaf module (no vipfluid imports), so that the state file and the run outputs share it."""
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def write_atomic(path: Path, write) -> None:
    """Write a file under a temporary name beside ``path`` and rename it into place, so a reader
    never sees half of it; ``write(tmp)`` writes the temporary file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


_atomic = write_atomic   # the old private name (io/mesh.py)


def write_json_atomic(path: Path, data) -> None:
    def w(tmp):
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=_jsonable)
            f.write("\n")
    write_atomic(Path(path), w)


def _jsonable(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return str(o)
