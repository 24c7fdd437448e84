"""``docs/config.md``, generated from the structured config schema: ``python -m pipeline.config_doc --write``.

Every key of :class:`pipeline.config.Config` gets its type (the dataclass annotation), its default (the value
of the default composition, ``conf/config.yaml`` with its group defaults, before interpolations resolve) and
one line: the field's comment in its dataclass (the comment at the end of its line and the comment lines
that continue it, and a ``#:`` block directly above it; a plain comment block above only when the line has
no comment of its own), else the key's comment in the group's default YAML
(``conf/<group>/default.yaml``, ``conf/scene/demo.yaml``). A nested config without a comment gets the first
sentence of its dataclass's docstring. ``--check`` exits 1 when the file on
disk differs (``tests/foundation/test_config_doc.py`` runs the same comparison).
"""

from __future__ import annotations

import dataclasses
import inspect
import io
import re
import sys
import tokenize
import typing
from functools import lru_cache
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "docs" / "config.md"
#: longest default shown in a table cell (longer lists and mappings are abbreviated)
MAX_DEFAULT = 60
#: longest description (cut at a sentence or clause boundary)
MAX_LINE = 220

HEADER = """# Configuration reference

Generated from the structured config schema (`pipeline/config.py` and each package's `config.py`) by
`python -m pipeline.config_doc --write`; a test fails when this file and the schema disagree. Every key can
be set on the command line (`python -m pipeline key=value`, `make localize ARGS='key=value'`); groups select
a whole file of `conf/<group>/` (`memory=fast`), `profile=fast` every group's fast option at once.
Defaults are those of the default composition (`conf/config.yaml`: `scene=demo` and each group's
`default.yaml`); `python -m pipeline --cfg job [overrides]` prints the composed config of any command line,
`python -m pipeline list` the scenes, stages, methods and group options. Keys under `runtime` and `paths`
(and `device`, `workers`, `progress`, `debug`, `log_level` anywhere) never enter an artifact key.
Problems and their fixes: [troubleshooting](troubleshooting.md).
"""


@dataclasses.dataclass
class Row:
    key: str
    type: str
    default: str
    doc: str


def _field_comments(cls: type) -> dict[str, str]:
    """{field name: its comment} from the source of dataclass ``cls`` (module doc)."""
    try:
        src = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    lines = src.splitlines()
    comments: dict[int, str] = {}            # line index -> comment text
    code_lines: set[int] = set()
    try:
        for tok in tokenize.generate_tokens(io.StringIO(src).readline):
            if tok.type == tokenize.COMMENT:
                comments[tok.start[0] - 1] = tok.string.lstrip("#").lstrip(":").strip()
            elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
                                  tokenize.ENDMARKER):
                code_lines.add(tok.start[0] - 1)
    except tokenize.TokenError:
        return {}
    out = {}
    field_re = re.compile(r"^(\s+)(\w+)\s*:")
    for i, line in enumerate(lines):
        m = field_re.match(line)
        if not m or i not in code_lines:
            continue
        name, indent = m.group(2), len(m.group(1))
        parts = []
        j = i - 1                                  # a comment block directly above, at the field's indent
        above = []
        while j >= 0 and j in comments and j not in code_lines and \
                len(lines[j]) - len(lines[j].lstrip()) == indent and not lines[j].lstrip().startswith("# --"):
            above.insert(0, comments[j])
            j -= 1
        explicit = bool(above) and lines[j + 1].lstrip().startswith("#:")
        if explicit or i not in comments:          # a plain block above may head several fields: only without
            parts += above                         # a comment of the field's own
        if i in comments:                          # the comment at the end of the line ...
            parts.append(comments[i])
            k = i + 1                              # ... and comment-only lines indented under it
            while k < len(lines) and k in comments and k not in code_lines and \
                    len(lines[k]) - len(lines[k].lstrip()) > indent:
                parts.append(comments[k])
                k += 1
        text = " ".join(p for p in parts if p)
        if text:
            out[name] = text
    return out


def _yaml_comments(path: Path) -> dict[str, str]:
    """{dotted key: its end-of-line comment} of a conf YAML file (block mappings; comment-only lines below a
    key that are indented deeper continue its comment)."""
    out: dict[str, str] = {}
    if not path.is_file():
        return out
    stack: list[tuple[int, str]] = []
    last: str | None = None
    last_indent = 0
    for line in path.read_text().splitlines():
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if stripped.startswith("#"):
            if last is not None and indent > last_indent:
                out[last] = (out.get(last, "") + " " + stripped.lstrip("#").strip()).strip()
            continue
        m = re.match(r"^(\s*)([A-Za-z_][\w-]*):(?:\s|$)(.*)$", line)
        if not m:
            last = None
            continue
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, m.group(2)))
        key = ".".join(k for _, k in stack)
        rest = m.group(3)
        hash_at = rest.find(" #") if not rest.startswith("#") else 0
        last, last_indent = key, indent
        if hash_at >= 0 and rest.count('"', 0, max(hash_at, 0)) % 2 == 0:
            comment = rest[hash_at:].lstrip().lstrip("#").strip()
            if comment:
                out[key] = comment
    return out


def _rst_to_md(text: str) -> str:
    """``:func:`x``` / ``:mod:`~a.b``` -> `x` / `a.b`; ``double backticks`` -> `single`."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return re.sub(r"``([^`]+)``", r"`\1`", text)


def _one_line(text: str) -> str:
    text = " ".join(_rst_to_md(text).split())
    if len(text) <= MAX_LINE:
        return text
    cuts = [m.start() for m in re.finditer(r"[.;:,] ", text[:MAX_LINE]) if text[max(0, m.start() - 3):m.start()]
            not in ("e.g", "i.e")]                 # never inside "e.g." / "i.e."
    cut = max(cuts, default=-1)
    return (text[:cut] if cut > 40 else text[:MAX_LINE]).rstrip(" .;:,") + " ..."


def _class_line(cls: type) -> str:
    doc = inspect.getdoc(cls) or ""
    if not doc or doc.startswith(cls.__name__ + "("):   # the dataclass's generated signature
        return ""
    return _one_line(doc.split("\n\n")[0].split(". ")[0].rstrip("."))


def _type_name(tp) -> str:
    if isinstance(tp, str):
        name = tp
    elif isinstance(tp, type):
        name = tp.__name__
    else:
        name = str(tp).replace("typing.", "")
    name = re.sub(r"\bList\b", "list", name)
    name = re.sub(r"\bDict\b", "dict", name)
    name = re.sub(r"\bOptional\[(.*)\]$", r"\1 | None", name)
    return re.sub(r"\b(?:\w+\.)+(\w+)", r"\1", name)


def _fmt_value(v) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if v else '""'
    if isinstance(v, list):
        inner = ", ".join(_fmt_value(x) for x in v)
        s = f"[{inner}]"
        if len(s) > MAX_DEFAULT:
            head = ""
            for x in v:
                nxt = (head + ", " if head else "") + _fmt_value(x)
                if len(nxt) > MAX_DEFAULT - 12:
                    break
                head = nxt
            s = f"[{head}, ... ({len(v)})]"
        return s
    if isinstance(v, dict):
        full = "{" + ", ".join(f"{k}: {_fmt_value(x)}" for k, x in v.items()) + "}"
        names = "{" + ", ".join(map(str, v)) + "}"
        if len(full) <= MAX_DEFAULT:
            return full
        return names if len(names) <= MAX_DEFAULT else f"{{{len(v)} entries}}"
    return repr(v) if isinstance(v, float) and v != v else str(v)


def _cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


@lru_cache(maxsize=1)
def _composed() -> dict:
    from omegaconf import OmegaConf

    from pipeline.runner import compose

    return OmegaConf.to_container(compose([]), resolve=False)


def rows() -> list[Row]:
    """One :class:`Row` per key of the schema, depth first in field order."""
    from pipeline.config import Config

    from pipeline.config import CONF_DIR

    composed = _composed()
    out: list[Row] = []
    yaml_notes: dict[str, str] = {}
    for f in dataclasses.fields(Config):
        d = CONF_DIR / f.name
        name = "demo.yaml" if f.name == "scene" else "default.yaml"
        yaml_notes.update({f"{f.name}.{k}": v for k, v in _yaml_comments(d / name).items()})

    def walk(cls: type, values: dict, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        notes = _field_comments(cls)
        for f in dataclasses.fields(cls):
            key = f"{prefix}{f.name}"
            tp = hints.get(f.name, f.type)
            value = values.get(f.name) if isinstance(values, dict) else None
            if isinstance(tp, type) and dataclasses.is_dataclass(tp):
                out.append(Row(key, "group" if not prefix else "section", "", _one_line(notes.get(f.name, "")) or
                               _class_line(tp)))
                walk(tp, value if isinstance(value, dict) else {}, key + ".")
                continue
            note = notes.get(f.name) or yaml_notes.get(key, "")
            out.append(Row(key, _type_name(tp), _fmt_value(value), _one_line(note)))

    walk(Config, composed, "")
    return out


def markdown() -> str:
    """The text of docs/config.md."""
    rs = rows()
    lines = [HEADER]
    top = [r for r in rs if "." not in r.key]
    scalars = [r for r in top if r.type != "group"]
    lines += ["## Top level", "", "| key | type | default | description |", "|---|---|---|---|"]
    lines += [f"| `{r.key}` | {_cell(r.type)} | `{_cell(r.default)}` | {_cell(r.doc)} |" for r in scalars]
    for g in (r for r in top if r.type == "group"):
        lines += ["", f"## `{g.key}`", ""]
        if g.doc:
            lines += [g.doc + ".", ""] if not g.doc.endswith((".", "...")) else [g.doc, ""]
        lines += ["| key | type | default | description |", "|---|---|---|---|"]
        for r in rs:
            if not r.key.startswith(g.key + "."):
                continue
            if r.type == "section":
                lines.append(f"| **`{r.key}`** | | | {_cell(r.doc)} |")
            else:
                lines.append(f"| `{r.key}` | {_cell(r.type)} | `{_cell(r.default)}` | {_cell(r.doc)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = ("usage: python -m pipeline.config_doc [--write | --check]\n\n"
             "Prints docs/config.md generated from the config schema; --write writes it, --check exits 1 when stale.")
    if any(a in ("-h", "--help") for a in argv):
        print(usage)
        return 0
    if len(argv) > 1 or (argv and argv[0] not in ("--write", "--check")):
        print(f"error: unknown arguments {' '.join(argv)}; {usage.splitlines()[0]}", file=sys.stderr)
        return 2
    text = markdown()
    if not argv:
        print(text, end="")
    elif argv[0] == "--write":
        DOC.write_text(text)
        print(f"wrote {DOC} ({sum(1 for ln in text.splitlines() if ln.startswith('| `'))} keys)")
    else:
        if not DOC.exists() or DOC.read_text() != text:
            print(f"{DOC} is stale: run python -m pipeline.config_doc --write", file=sys.stderr)
            return 1
        print(f"{DOC} is up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
