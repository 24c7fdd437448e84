"""Table V(a): ablation of LagMemo on one scene (``python -m pipeline.eval.ablate [out=DIR | publish=true] [hydra overrides]``).

Variants (each appended to the user's overrides; upstream stages shared through the cache):

* ``full``: the configured system;
* ``no-keyframes``: keyframe retrieval off (``recon.keyframes=false``);
* ``autoencoder``: codebook replaced by the autoencoder quantizer (``memory.quantizer=autoencoder``,
  a field override so that it composes with any memory profile such as ``memory=fast``);
* ``paper-codebook``: the paper's codebook size (k1 = 32, k2 = 5: 160 entries) with the
  association reading only the training views, i.e. the memory as the paper's numbers give it
  on this CPU profile (see docs/memory.md, "Codebook size and association views").

For each: mean PSNR of the reconstruction and top-5 success per modality of the LagMemo
method the ``score`` stage reports (``lagmemo``, ``lagmemo-no-keyframes``, ``lagmemo-autoencoder``).
Writes ``ablation_<scene>.json`` and ``.md`` under the artifact root's ``studies/`` folder (``out=DIR``
elsewhere; ``publish=true`` into ``benchmarks/results``, where ``benchmarks/RESULTS.md`` picks the markdown
up at its next rewrite; :mod:`pipeline.studies`), prints the markdown and where it went.
"""

from __future__ import annotations

import json
import math
import sys

from pipeline.errors import UserError
from pipeline.studies import OUT_USAGE, answer_help, split_opts, study_out

VARIANTS = {
    "full": [],
    "no-keyframes": ["recon.keyframes=false"],
    "autoencoder": ["memory.quantizer=autoencoder"],
    "paper-codebook": ["memory.codebook.sizing=fixed", "memory.codebook.k1=32", "memory.codebook.k2=5", "memory.association.frame_stride=2",
                       "memory.association.max_views=120", "memory.label=paper-codebook"],
}
CLI_OPTS = ("out", "publish")
USAGE = f"""usage: python -m pipeline.eval.ablate [options] [hydra overrides ...]   (make ablate SCENE=... ARGS='...')

Table V(a): LagMemo's variants (full, no-keyframes, autoencoder, paper-codebook) through score on one scene;
writes ablation_<scene>.{{json,md}}.

options:
{OUT_USAGE}
"""


def fmt_cell(x, pct=True) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{100 * x:.1f}" if pct else f"{x:.2f}"


def ablation_rows(overrides: list[str], variants: dict[str, list[str]] | None = None, run=None, compose=None) -> list[dict]:
    """Run every variant through ``score``; one row per variant (and one for VLMaps from the full run).

    ``run`` / ``compose`` default to :func:`pipeline.runner.run_target` / :func:`pipeline.runner.compose`
    (injectable for tests).
    """
    if run is None or compose is None:
        from pipeline import runner

        run, compose = run or runner.run_target, compose or runner.compose
    rows = []
    for name, extra in (variants or VARIANTS).items():
        cfg = compose(list(overrides) + list(extra))
        arts = run(cfg, "score")
        scores = arts["score"].table("scores")
        psnr = arts["reconstruct"].attrs.get("mean_psnr")
        methods = list(dict.fromkeys(scores["method"]))
        lag = next((m for m in methods if m.startswith("lagmemo")), None)
        if lag is None:
            raise UserError(f"ablation variant {name}: the score artifact has no LagMemo method; keep 'lagmemo' in localize.methods")
        todo = [(name, lag)] + ([("full", "vlmaps")] if name == "full" and "vlmaps" in methods else [])
        for variant, m in todo:
            s = scores[scores["method"] == m].set_index("modality")
            rows.append({"variant": variant, "method": m, "mean_psnr": None if m == "vlmaps" else psnr,
                         **{mod: float(s.loc[mod, "success"]) if mod in s.index else None
                            for mod in ("object", "text", "image", "average")},
                         "n": int(s.loc["average", "n"]) if "average" in s.index else 0,
                         "score_key": arts["score"].key})
    return rows


def ablation_markdown(rows: list[dict], scene: str, overrides: list[str]) -> str:
    out = [f"### Table V(a): ablation on scene `{scene}`", "",
           f"Overrides: `{' '.join(overrides) or '(none)'}`. Top-5 success (%) within 1.5 m on the ground plane.", "",
           "| Variant | Method | Mean PSNR (dB) | Object | Text | Image | Average | n |",
           "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['variant']} | {r['method']} | {fmt_cell(r['mean_psnr'], pct=False)} | {fmt_cell(r['object'])} | "
                   f"{fmt_cell(r['text'])} | {fmt_cell(r['image'])} | {fmt_cell(r['average'])} | {r['n']} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> str:
    argv = list(sys.argv[1:] if argv is None else argv)
    if answer_help(argv, USAGE):
        return ""

    from pipeline import runner

    opts, overrides = split_opts(argv, CLI_OPTS)
    cfg0 = runner.compose(overrides)
    dest = study_out(opts, cfg0.paths.artifacts)
    runner.configure_threads(cfg0)
    rows = ablation_rows(overrides)
    md = ablation_markdown(rows, str(cfg0.scene.name), overrides)
    dest.path.mkdir(parents=True, exist_ok=True)
    scene = str(cfg0.scene.name)
    (dest.path / f"ablation_{scene}.json").write_text(json.dumps({"scene": scene, "overrides": overrides,
                                                                "rows": rows}, indent=2))
    (dest.path / f"ablation_{scene}.md").write_text(md)
    print(md)
    print(f"written: {dest.path / f'ablation_{scene}.md'} (.json){' [published]' if dest.publish else ''}")
    return md


if __name__ == "__main__":
    try:
        main()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
