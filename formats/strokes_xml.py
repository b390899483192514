"""XML for the stroke readers (SVG, InkML), parsed safely: no DTD or entity is ever fetched,
no entity is declared or expanded, and elements nest at most :data:`MAX_XML_DEPTH` deep.

A document is scanned once by expat with handlers that refuse what could make it read
other files or grow without bound — an entity declaration (the billion laughs, an
external entity naming a local file or a URL) and a reference to an entity only a DTD
could declare — and count the nesting; then ElementTree builds the tree. A DOCTYPE naming
an external DTD (``<!DOCTYPE svg PUBLIC "-//W3C//DTD SVG 1.1//EN" …>``, as editors write)
is allowed: it is never fetched. Everything refused is an :class:`InputError`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import xml.parsers.expat as expat

from sketchanim.engine.errors import InputError

#: How deep elements may nest (editors nest layers and groups a few levels; SVG's reader
#: does work at every level for each element below it).
MAX_XML_DEPTH = 100

WITHOUT_ENTITIES = "sketchanim reads XML without entity declarations"


class _Refused(Exception):
    """Raised from an expat handler to stop the scan; carries the message."""


def parse_xml(data: bytes | str) -> ET.Element:
    """The root element of an XML document, after a scan that refuses entity declarations,
    references to undeclared entities and nesting deeper than :data:`MAX_XML_DEPTH`.

    Parameters
    ----------
    data : bytes or str
        The document; bytes are decoded as its XML declaration says (an encoding Python
        does not know is an InputError), text is read as it is (a leading byte order
        mark dropped).

    Raises
    ------
    InputError
        ``is not valid XML: …`` with expat's line and column, or what was refused.
    """
    if isinstance(data, str):
        data = data.lstrip("\ufeff")
    _scan(data)
    try:
        return ET.fromstring(data)
    except ET.ParseError as err:
        raise InputError(f"is not valid XML: {err}") from None


def _scan(data: bytes | str) -> None:
    scanner = expat.ParserCreate()
    depth = 0

    def start(name: str, attributes: dict[str, str]) -> None:
        nonlocal depth
        depth += 1
        if depth > MAX_XML_DEPTH:
            raise _Refused(
                f"elements nest more than {MAX_XML_DEPTH} deep (<{name.rsplit('}', 1)[-1]}> "
                f"at line {scanner.CurrentLineNumber}); sketchanim reads at most "
                f"{MAX_XML_DEPTH} levels"
            )

    def end(name: str) -> None:
        nonlocal depth
        depth -= 1

    def entity(name: str, is_parameter: int, *rest: object) -> None:  # unparsed ones too
        kind = "parameter entity" if is_parameter else "entity"
        raise _Refused(
            f"declares the XML {kind} {name!r} (line {scanner.CurrentLineNumber}); "
            f"{WITHOUT_ENTITIES}"
        )

    def skipped(name: str, is_parameter: int) -> None:
        raise _Refused(
            f"refers to the entity {name!r} (line {scanner.CurrentLineNumber}), which only a "
            f"DTD could declare; sketchanim does not read DTDs"
        )

    scanner.StartElementHandler = start
    scanner.EndElementHandler = end
    scanner.EntityDeclHandler = entity
    scanner.SkippedEntityHandler = skipped
    try:
        scanner.Parse(data, True)
    except _Refused as err:
        raise InputError(str(err)) from None
    except expat.ExpatError as err:
        raise InputError(f"is not valid XML: {err}") from None
    except (LookupError, ValueError) as err:  # an encoding Python cannot decode
        raise InputError(f"is not valid XML: {err}") from None
