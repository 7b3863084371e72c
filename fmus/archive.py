"""Reproducible FMU archives: a GUID derived from the content, fixed zip metadata.

Two builds of the same tree give byte-identical ``.fmu`` files: every zip entry carries
the same timestamp (1980-01-01, the zip epoch), mode 0644, and the entries are written
in sorted order; the model description's GUID is a digest of everything the FMU is
made of (its model description without the GUID, every other member but the compiled
binaries, and the sources the binaries are compiled from), so a changed parameter-file
entry, a changed source or a changed variable gives another GUID.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import uuid
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

__all__ = ["ZIP_EPOCH", "content_guid", "read_members", "set_guid", "write_fmu"]

ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)
FILE_MODE = 0o644
_DATE_ATTRIBUTE = "generationDateAndTime"


def read_members(path: Path) -> dict[str, bytes]:
    """Every file member of a zip archive, by name (folders are implied by the names)."""
    with zipfile.ZipFile(path) as z:
        return {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}


def _without_guid(model_description: bytes) -> ET.Element:
    root = ET.fromstring(model_description)
    root.attrib.pop("guid", None)
    root.attrib.pop("instantiationToken", None)  # FMI 3.0's name for it
    root.attrib.pop(_DATE_ATTRIBUTE, None)
    return root


def content_guid(model_description: bytes, members: Mapping[str, bytes], sources: Iterable[bytes] = ()) -> str:
    """``{uuid}`` from the SHA-256 of the FMU's content (binaries excluded, their sources in)."""
    h = hashlib.sha256()
    h.update(ET.tostring(_without_guid(model_description), encoding="utf-8"))
    for name in sorted(members):
        if name == "modelDescription.xml" or name.startswith("binaries/"):
            continue
        h.update(b"\0" + name.encode() + b"\0" + hashlib.sha256(members[name]).digest())
    for src in sources:
        h.update(b"\1" + hashlib.sha256(src).digest())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"


def set_guid(model_description: bytes, guid: str, attribute: str = "guid") -> bytes:
    """The model description with ``guid`` in place and no generation timestamp."""
    root = _without_guid(model_description)
    items = list(root.attrib.items())
    root.attrib.clear()
    for k, v in items:
        root.set(k, v)
        if k == "modelName":
            root.set(attribute, guid)
    if attribute not in root.attrib:
        root.set(attribute, guid)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def write_fmu(path: Path, members: Mapping[str, bytes]) -> Path:
    """Write ``members`` as a zip at ``path`` (atomically): sorted, fixed time, mode 0644."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".fmu", dir=path.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name in sorted(members):
                info = zipfile.ZipInfo(name, date_time=ZIP_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.create_system = 3  # Unix, so the mode below is read
                info.external_attr = (0o100000 | FILE_MODE) << 16
                z.writestr(info, members[name], compresslevel=9)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
