"""The dev-house calibration study of the navigation verifier (``make calibrate-verify``).

``python -m pipeline.nav.calibrate [houses=2,3,4] [scene=eval_house] [out=DIR | publish=true] [overrides ...]``
(``make calibrate-verify ARGS=...``) runs or reuses the ``goals`` stage of each dev house (default: the
study houses of ``conf/tune/lagmemo.yaml``; other seeds are refused) and, for every goal, renders RGB-D
frames with the navigation simulator (:class:`pipeline.nav.sim.ProceduralSim`, the exploration's sensor
at the scene's resolution):

* **positives**: up to ``nav.calibrate.pos_frames`` views of the goal's target instances, from navigable
  cells ``dist_min_m``-``dist_max_m`` from an instance's centre (ground plane), facing it, in which the
  instance covers at least ``min_visible_frac`` of the pixels;
* **negatives**: one such view of each of the ``neg_instances`` nearest instances of other categories
  (nearest to a target), and ``room_frames`` frames of the first target's room from random navigable
  cells and headings; a negative shows at most ``max_target_frac`` target pixels.

Ground truth (instances, instance buffers, rooms) only places the camera and labels the frames: a
scorer-side calibration that feeds nothing to any method at run time except the thresholds it picks.
The scores are the verifier's own, computed exactly as the agent computes them: ``Verifier.check`` of
:mod:`pipeline.nav.verify` on the frame, with the goal embedding :func:`pipeline.eval.localize.encode_goals`
makes for ``localize`` (object / text: the best eligible mask's cosine; image: the RANSAC inlier count with
``image_mode=orb`` and the mask cosine with the goal picture's embedding with ``image_mode=embedding``).

Per modality and score: ROC AUC (:func:`roc_auc`), the threshold that maximises balanced accuracy
(:func:`best_threshold`; ties go to the lower threshold) and TPR / FPR there. The verifier has one
threshold for object and text goals (``text_threshold``): it is chosen on their pooled frames. The image
mode is the one with the higher AUC (a tie keeps ``orb``). Writes ``verify_calibration.{json,md}`` and
the per-frame scores ``verify_calibration.parquet`` under the artifact root's ``studies/`` folder
(``out=DIR`` elsewhere; ``publish=true`` into ``benchmarks/results/``, :mod:`pipeline.studies`).

Modules: :mod:`~pipeline.nav.calibrate.stats` (AUC, thresholds, the choice), :mod:`~pipeline.nav.calibrate.frames`
(the rendered views and scans, one house's scores), :mod:`~pipeline.nav.calibrate.report` (the markdown) and
:mod:`~pipeline.nav.calibrate.cli` (the command line).
"""

from pipeline.nav.calibrate.cli import CLI_OPTS, main, validate_calibrate
from pipeline.nav.calibrate.frames import FrameBank, calibrate_house, goal_frames, goal_scans, instance_labels, replay_view
from pipeline.nav.calibrate.report import house_counts, summary_markdown
from pipeline.nav.calibrate.stats import (SCAN_GROUPS, THRESHOLD_DECIMALS, best_scan_threshold, best_threshold, floor_to,
                                          quantiles, rates, roc_auc, scan_matrix, scan_rates, scan_study, study,
                                          summarize)

__all__ = ["CLI_OPTS", "FrameBank", "SCAN_GROUPS", "THRESHOLD_DECIMALS", "best_scan_threshold", "best_threshold",
           "calibrate_house", "floor_to", "goal_frames", "goal_scans", "house_counts", "instance_labels", "main", "quantiles", "rates",
           "replay_view", "roc_auc", "scan_matrix", "scan_rates", "scan_study", "study", "summarize", "summary_markdown",
           "validate_calibrate"]
