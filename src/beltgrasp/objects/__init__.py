"""Object models and databases, novel objects, and the paper's clutter scenarios.

:func:`open_database` opens the database a command line names; the database kinds live in
:mod:`beltgrasp.objects.builtin` (the parametric built-in one) and :mod:`beltgrasp.objects.ycb`
(a folder of YCB scans), both on :class:`beltgrasp.objects.database.ObjectDatabase`.
"""

from __future__ import annotations

from pathlib import Path

from beltgrasp.errors import InputDataError
from beltgrasp.objects.database import BUILTIN_SPEC, YCB_AUTO_SPEC, ObjectDatabase


def open_database(spec: str | Path) -> ObjectDatabase:
    """Open the database named on a command line.

    Args:
        spec: ``"builtin"`` (the parametric database inside the package), ``"ycb"`` (the YCB folder
            found by :func:`beltgrasp.objects.ycb.find_ycb_root`), or the path of a folder in the
            YCB layout ``<root>/<name>/google_16k/textured.obj``.

    Raises:
        InputDataError: the spec is neither a known name nor an existing folder, or the folder holds
            no item in the YCB layout (the message says where the items might be).
    """
    text = str(spec)
    if text == BUILTIN_SPEC:
        from beltgrasp.objects.builtin import BuiltinDatabase

        return BuiltinDatabase()
    from beltgrasp.objects.ycb import YcbDatabase, find_ycb_root

    if text == YCB_AUTO_SPEC and not Path(text).is_dir():
        root = find_ycb_root()
        if root is None:
            raise InputDataError(
                "database 'ycb': no YCB folder found (looked for shared/ycb beside the checkout and "
                "the environment variable BELTGRASP_YCB_ROOT). Pass the folder's path instead."
            )
        return YcbDatabase(root)
    path = Path(text).expanduser()
    if not path.is_dir():
        what = "a file" if path.exists() else "neither 'builtin' nor an existing folder"
        raise InputDataError(
            f"database '{text}' is {what}. Pass --database builtin "
            "or the path of a YCB folder (<root>/<name>/google_16k/textured.obj)."
        )
    database = YcbDatabase(path)
    if not database.ids():
        raise InputDataError(f"database folder {path} holds no object. {_layout_hint(path)}")
    return database


def _layout_hint(path: Path) -> str:
    """Where the items of a YCB folder might be, for the error of a folder that holds none."""
    layout = "A database folder holds one sub-folder per object: <root>/<name>/google_16k/textured.obj."
    if (path / "google_16k").is_dir() or path.name == "google_16k":
        item = path if path.name != "google_16k" else path.parent
        return f"{layout} {path} looks like one object's folder: pass its parent, {item.parent}."
    deeper = sorted({p.parents[2] for p in path.glob("*/*/google_16k/textured.obj")})
    if deeper:
        return f"{layout} Objects were found one level down, in {', '.join(str(d) for d in deeper[:3])}."
    return layout
