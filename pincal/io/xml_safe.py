"""Refuse hostile XML before any parser with entity support sees it.

URDF files are XML. A document type declaration can define entities that
expand exponentially ("billion laughs") or pull in external files (XXE).
A URDF never needs either, so pincal refuses any ``<!DOCTYPE``, entity
declaration or external reference outright, using the standard library's
expat parser with those handlers set to fail, before handing the text to
Pinocchio, yourdfpy or xacro.
"""

from __future__ import annotations

import os
import xml.parsers.expat
from pathlib import Path

from pincal.exceptions import InputError, MissingFileError

__all__ = ["check_xml_safe", "read_xml_text", "MAX_XML_BYTES"]

MAX_XML_BYTES = 64 * 1024 * 1024


class _Refused(Exception):
    pass


def check_xml_safe(text: str | bytes, *, source: str = "<xml>") -> None:
    """Raise :class:`InputError` if ``text`` is not well-formed or declares a DTD/entities."""
    parser = xml.parsers.expat.ParserCreate()

    def refuse(what: str):
        def handler(*args):  # noqa: ANN002
            raise _Refused(what)

        return handler

    parser.StartDoctypeDeclHandler = refuse("a <!DOCTYPE> declaration")
    parser.EntityDeclHandler = refuse("an entity declaration")
    parser.UnparsedEntityDeclHandler = refuse("an unparsed entity declaration")
    parser.ExternalEntityRefHandler = refuse("an external entity reference")
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    try:
        parser.Parse(text, True)
    except _Refused as err:
        raise InputError(
            f"refused: the XML contains {err}; URDF files need no DTD or entities "
            "(this guards against entity-expansion and external-entity attacks)",
            source=source,
        ) from None
    except xml.parsers.expat.ExpatError as err:
        raise InputError(f"not well-formed XML: {err}", source=source) from None


def read_xml_text(path: str | os.PathLike[str], *, max_bytes: int = MAX_XML_BYTES) -> str:
    """Read an XML file as text after the safety check."""
    p = Path(path)
    if not p.exists():
        raise MissingFileError(source=str(p))
    if not p.is_file():
        raise InputError("is not a file, expected an XML file", source=str(p))
    size = p.stat().st_size
    if size > max_bytes:
        raise InputError(f"file is {size} bytes, above the {max_bytes} byte limit", source=str(p))
    from pincal.io.atomic import read_bytes

    raw = read_bytes(p)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text (byte {err.start})", source=str(p)) from None
    check_xml_safe(text, source=str(p))
    return text
