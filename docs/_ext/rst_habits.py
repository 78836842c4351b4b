"""Griffe extension of the docs site: renders the reST habits of this project's Markdown docstrings.

The docstrings stay the single source, unedited; when the site loads them this extension rewrites,
outside code blocks:

- roles (``:class:`Name```, ``:func:``, ``:mod:``, ``:meth:``, ``:data:``, ``:attr:``; ``~`` shows
  the last name only) into cross-references to the API reference, the target resolved in the scope
  of the documented object; a target the site does not document stays inline code (an *optional*
  autoref of mkdocs-autorefs, so it never fails ``--strict``);
- a line ending in reST's literal-block marker ``::`` into one ending in ``:`` (the indented block
  after it is already a Markdown code block);
- ``a, b: description`` in an ``Args:`` section into one entry per name, so each name is checked
  against the signature;
- a python-control "Block header" section (labels ``Inputs``, ``State``, ... in a column, values
  beside them) into a Markdown definition list.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import griffe

__all__ = ["ReSTHabits", "rewrite"]

_ROLE = re.compile(r":(?:class|func|mod|meth|data|attr|obj|exc|const):`(~?)([^`]+)`")
_PARAM_SECTION = re.compile(r"^(\s*)(?:Args|Arguments|Parameters|Params|Other Parameters|Keyword Args"
                            r"|Keyword Arguments):\s*$")
_GROUPED_PARAM = re.compile(r"^(\s+)(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)+)\s*:(.*)$")
_BLOCK_HEADER = re.compile(r"^Block header\b")
_UNDERLINE = re.compile(r"^-{3,}\s*$")
_HEADER_ROW = re.compile(r"^([A-Z][A-Za-z ]{0,24}?)\s{2,}(\S.*)$")
_FENCE = re.compile(r"^\s*(```|~~~)")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def _target_path(obj: griffe.Object, target: str) -> str:
    """The full path of ``target`` as seen from ``obj``'s scope, else ``target`` itself."""
    head, dot, rest = target.partition(".")
    try:
        path = obj.resolve(head)
    except (griffe.NameResolutionError, AttributeError):
        return target
    return path + dot + rest


def _roles(line: str, obj: griffe.Object) -> str:
    def crossref(match: re.Match[str]) -> str:
        short, target = match.group(1), match.group(2).strip()
        shown = target.rsplit(".", 1)[-1] if short else target
        return f'<autoref identifier="{_target_path(obj, target)}" optional><code>{shown}</code></autoref>'

    return _ROLE.sub(crossref, line)


def _split_grouped_params(lines: list[str]) -> list[str]:
    out: list[str] = []
    section_indent: int | None = None
    i = 0
    while i < len(lines):
        line = lines[i]
        header = _PARAM_SECTION.match(line)
        if header:
            section_indent = len(header.group(1))
            out.append(line)
            i += 1
            continue
        if section_indent is not None and line.strip() and _indent(line) <= section_indent:
            section_indent = None
        grouped = _GROUPED_PARAM.match(line) if section_indent is not None else None
        if not grouped:
            out.append(line)
            i += 1
            continue
        indent, names, first = grouped.groups()
        end = i + 1
        while end < len(lines) and lines[end].strip() and _indent(lines[end]) > len(indent):
            end += 1
        for name in re.split(r"\s*,\s*", names):
            out.append(f"{indent}{name}:{first}")
            out.extend(lines[i + 1:end])
        i = end
    return out


def _block_header_lists(lines: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(lines):
        out.append(lines[i])
        if not (_BLOCK_HEADER.match(lines[i]) and i + 1 < len(lines) and _UNDERLINE.match(lines[i + 1])):
            i += 1
            continue
        out.append(lines[i + 1])
        i += 2
        column = 0
        while i < len(lines):
            line = lines[i]
            row = _HEADER_ROW.match(line)
            if row:
                column = row.start(2)
                out.extend(["", row.group(1).rstrip(), f":   {row.group(2)}"])
            elif not line.strip():
                out.append("")
            elif _indent(line) > 0 and column:
                out.append("    " + (line[column:] if _indent(line) >= column else line.lstrip()))
            else:
                break
            i += 1
        out.append("")
    return out


def _outside_code(lines: list[str], obj: griffe.Object) -> list[str]:
    """Roles and ``::`` rewritten, except inside fenced blocks and reST literal blocks."""
    out: list[str] = []
    fence: str | None = None
    literal_indent: int | None = None
    for line in lines:
        if fence is not None:
            if line.strip().startswith(fence):
                fence = None
            out.append(line)
            continue
        if literal_indent is not None:
            if not line.strip() or _indent(line) > literal_indent:
                out.append(line)
                continue
            literal_indent = None
        opened = _FENCE.match(line)
        if opened:
            fence = opened.group(1)
            out.append(line)
            continue
        line = _roles(line, obj)
        stripped = line.rstrip()
        if stripped.endswith("::") and not stripped.endswith(":::"):
            literal_indent = 4 if line.startswith(":   ") else _indent(line)  # a definition's body is indented 4
            line = stripped[:-1] if stripped.strip() != "::" else ""
        out.append(line)
    return out


def rewrite(text: str, obj: griffe.Object) -> str:
    """``text``, the docstring of ``obj``, with the project's reST habits in Markdown."""
    lines = _block_header_lists(text.split("\n"))
    lines = _split_grouped_params(lines)
    return "\n".join(_outside_code(lines, obj))


def _objects(obj: griffe.Object) -> Iterator[griffe.Object]:
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _objects(member)


class ReSTHabits(griffe.Extension):
    """Rewrites every docstring of a loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        for obj in _objects(pkg):
            if obj.docstring is not None:
                obj.docstring.value = rewrite(obj.docstring.value, obj)
