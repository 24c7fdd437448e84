"""What the pipeline offers, read from the code and ``conf/``: commands, stages, config groups, scenes, methods
and profiles. ``python -m pipeline list`` prints :func:`listing`; ``python -m pipeline --help`` prints
:func:`help_text` (Hydra's help template is ``${lagmemo_help:}``, registered in :mod:`pipeline.config`).

Nothing here imports a stage or torch: stage descriptions come from the first line of each
``stages/<name>.py`` docstring (read with :mod:`ast`), the options from the YAML files of ``conf/``.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CONF = REPO / "conf"

#: the commands of ``python -m pipeline`` (the first argument; ``run`` when none is given)
COMMANDS = {
    "run": "run stage=NAME (default score) and its upstream; cached stages are reused",
    "status": "each stage's key for the scene: cached or not, size, time",
    "clean": "remove leftover tmp and damaged directories (clean.unreferenced=true: unused ones too)",
    "view": "serve the browser viewer of the scene's cached artifacts (view.port=8080)",
    "list": "print the scenes, stages, methods and profiles",
}
#: folders under conf/ that are not config groups of a run: Hydra's own and the study definitions
NOT_GROUPS = ("hydra", "tune")


def stage_names() -> tuple[str, ...]:
    """:data:`pipeline.runner.STAGE_NAMES`, read from its source (importing the runner imports torch)."""
    tree = ast.parse((REPO / "pipeline" / "runner.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "STAGE_NAMES" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise RuntimeError("pipeline/runner.py defines no STAGE_NAMES")


def stages() -> dict[str, str]:
    """{stage name: one line} in pipeline order (:func:`stage_names`)."""
    out = {}
    for n in stage_names():
        doc = ast.get_docstring(ast.parse((REPO / "stages" / f"{n}.py").read_text())) or ""
        first = doc.split("\n\n")[0].replace("\n", " ")
        line = first.split(":", 1)[1].strip() if first.startswith("Stage") and ":" in first else first
        line = line.split(". ")[0].rstrip(".")
        if len(line) > 90:                          # one line: cut at the last comma before 90 characters
            line = line[:line.rfind(", ", 0, 90)] + ", ..."
        out[n] = line
    return out


def options(group: str) -> list[str]:
    """The options of config group ``group`` (``conf/<group>/*.yaml``)."""
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def groups() -> dict[str, list[str]]:
    """{config group: its options} of a run (nested groups such as ``perception/train`` included)."""
    out = {}
    for d in sorted(p for p in CONF.rglob("*") if p.is_dir()):
        rel = d.relative_to(CONF).as_posix()
        if rel.split("/")[0] in NOT_GROUPS or not any(d.glob("*.yaml")):
            continue
        out[rel] = options(rel)
    return out


def defaults() -> dict[str, str]:
    """{group: its default option} from the defaults list of ``conf/config.yaml``."""
    from omegaconf import OmegaConf

    out = {}
    for item in OmegaConf.load(CONF / "config.yaml").defaults:
        if isinstance(item, str) or not hasattr(item, "items"):
            continue
        for k, v in item.items():
            if not str(k).startswith("override") and "/" not in str(k) and v is not None:
                out[str(k)] = str(v)
    return out


def methods() -> dict[str, list[str]]:
    """{"localize": goal localisation methods, "navigate": navigation methods} of the default config."""
    from omegaconf import OmegaConf

    loc = OmegaConf.load(CONF / "localize" / "default.yaml")
    nav = OmegaConf.load(CONF / "nav" / "default.yaml")
    return {"localize": [str(m) for m in loc.methods], "navigate": [str(m) for m in nav.methods]}


def listing() -> str:
    """The text of ``python -m pipeline list``."""
    d = defaults()
    lines = ["scenes (scene=NAME, default " + d.get("scene", "demo") + "):", "  " + ", ".join(options("scene")), "",
             "stages (stage=NAME, default score; each runs its upstream first):"]
    st = stages()
    w = max(map(len, st))
    lines += [f"  {n:<{w}}  {s}" for n, s in st.items()]
    m = methods()
    lines += ["", "methods:", f"  localize (localize.methods): {', '.join(m['localize'])}",
              f"  navigate (nav.method=NAME or all): {', '.join(m['navigate'])}", "",
              "profiles (profile=NAME, presets over several groups):",
              "  " + ", ".join(options("profile")), "",
              "config groups (group=option; default first):"]
    for g, opts in groups().items():
        if g in ("scene", "profile"):
            continue
        first = d.get(g)
        ordered = ([first] if first in opts else []) + [o for o in opts if o != first]
        lines.append(f"  {g}: {', '.join(ordered)}")
    return "\n".join(lines) + "\n"


def help_text() -> str:
    """The text of ``python -m pipeline --help`` (no ``$``: Hydra passes it through :class:`string.Template`)."""
    w = max(map(len, COMMANDS))
    lines = ["LagMemo memory pipeline: a language 3D Gaussian Splatting memory, goal localisation and navigation.", "",
             "usage: python -m pipeline [COMMAND] [key=value ...]      (-m: a Hydra multirun over comma lists)", "",
             "commands:"]
    lines += [f"  {c:<{w}}  {s}" for c, s in COMMANDS.items()]
    lines += ["", listing().rstrip("\n"), "",
              "examples:",
              "  python -m pipeline scene=tiny profile=fast           # the whole localisation pipeline, quickly",
              "  python -m pipeline stage=score_nav scene=demo        # through navigation",
              "  python -m pipeline status scene=demo",
              "  python -m pipeline -m memory.codebook.sizing=fixed memory.codebook.k1=32,64,96", "",
              "every key with its value: python -m pipeline --cfg job; reference: docs/config.md; "
              "Hydra's flags: --hydra-help"]
    return "\n".join(lines) + "\n"
