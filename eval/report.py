"""The evaluation report: summary and per-sequence tables (Markdown + JSON) and the papers' plots.

Where the dataset marks frames where the target is absent and the results
carry per-frame scores, the report also says how well the ``lost`` status
predicts absence (precision and recall of ``lost``, frames pooled over the
sequences; :func:`~.metrics.lost_vs_absent`) and how the target is
re-acquired after each absence (:mod:`.reacquire`, pooled over the sequences),
and the long-term scores as the vot-toolkit computes them (:mod:`.longterm`:
VOT-LT tracking precision/recall/F, VOTS absence-detection quality).

Plots need matplotlib (``pip install 'ettrack[plot]'``); without it the tables
are still written and the report says the plots were skipped.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ettrack.common.params import StatusParams
from ettrack.common.util import atomic_path, write_atomic

from .longterm import VOT_TOOLKIT_VERSION, LongtermSequence, precision_recall, quality_auxiliary
from .metrics import (
    NORM_PRECISION_THRESHOLDS,
    PRECISION_THRESHOLDS,
    SUCCESS_THRESHOLDS,
    LostCounts,
    SequenceScores,
    aggregate,
)
from .reacquire import ReacquireCounts


@dataclass
class TrackerScores:
    """One tracker's evaluation over a dataset."""

    name: str
    scores: list[SequenceScores]
    fps: float | None
    missing: list[str] = field(default_factory=list)  # sequences without a usable result
    # The lost-target signal against absence labels: counts per sequence that has both labels and scores.
    lost: dict[str, LostCounts] = field(default_factory=dict)
    status_params: StatusParams | None = None
    lost_no_labels: int = 0  # evaluated sequences without absence labels
    lost_no_scores: int = 0  # ... with labels but no usable score file (another tool's results)
    reacquire: ReacquireCounts | None = None  # pooled over the sequences counted in ``lost``
    longterm: list[LongtermSequence] = field(default_factory=list)  # those of them with scores (confidences)

    @property
    def lost_pooled(self) -> LostCounts:
        total = LostCounts()
        for c in self.lost.values():
            total = total + c
        return total

    def lost_summary(self) -> dict | None:
        """Pooled precision/recall of ``lost`` vs absent, with counts and thresholds; ``None`` if nothing to score."""
        if not self.lost:
            return None
        return {**_finite(self.lost_pooled.to_dict()), "sequences": len(self.lost),
                "without_labels": self.lost_no_labels, "without_scores": self.lost_no_scores,
                "params": self.status_params.to_dict() if self.status_params else None}

    def summary(self) -> dict:
        out = aggregate(self.scores) if self.scores else {"n_sequences": 0}
        out["fps"] = self.fps
        out["missing"] = self.missing
        lost = self.lost_summary()
        if lost is not None:
            out["lost_vs_absent"] = lost
        if self.reacquire is not None:
            out["reacquire"] = reacquire_summary(self.reacquire)
        if self.longterm:
            out["longterm"] = longterm_summary(self.longterm, self.reacquire)
        return out


def longterm_summary(seqs: list[LongtermSequence], reacquire: ReacquireCounts | None) -> dict:
    """The long-term scores of ``seqs`` as plain JSON: VOT-LT precision/recall/F (with the curves), VOTS's
    quality measures, and the frames to re-acquire (:func:`reacquire_summary`'s, pooled over the same labels)."""
    lt = {k: _plain(v) for k, v in precision_recall(seqs).items()}
    out = {"toolkit": f"vot-toolkit {VOT_TOOLKIT_VERSION}", "vot_lt": lt, "vots": quality_auxiliary(seqs)}
    if reacquire is not None:
        r = reacquire_summary(reacquire)
        out["frames_to_reacquire"] = {k: r[k] for k in ("median_frames", "stretches", "never", "frames")}
    return out


def longterm_lines(summaries: dict[str, dict]) -> list[str]:
    """The Markdown section on the long-term scores (empty when no tracker has them)."""
    rows = {n: s["longterm"] for n, s in summaries.items() if "longterm" in s}
    if not rows:
        return []
    lines = ["\n## Long-term scores\n",
             f"As vot-toolkit {VOT_TOOLKIT_VERSION}'s analyses compute them (docs/eval.md, \"Long-term results and "
             "scores\"): each frame's score is its confidence. VOT-LT tracking precision, recall and F on a box every "
             "frame (a `lost` frame's too: a low confidence says absent), at the confidence threshold of the best F "
             "(curves averaged over the sequences); VOTS absence-detection quality on the same run with no "
             "prediction where `lost` (frames reported absent / absent frames, over the sequences with more than 10 "
             "absent frames); median frames to re-acquire (never: not re-acquired).", "",
             "| tracker | F-score | precision | recall | threshold | absence quality (sequences) | "
             "re-acquire (median frames, never) | sequences |", "|---|---|---|---|---|---|---|---|"]
    for name, lt in rows.items():
        v, q = lt["vot_lt"], lt["vots"]
        adq = "n/a" if q["absence_quality"] is None else f"{q['absence_quality']:.3f}"
        ra = lt.get("frames_to_reacquire")
        med = ("n/a" if ra is None or ra["median_frames"] is None
               else ra["median_frames"] if isinstance(ra["median_frames"], str) else f"{ra['median_frames']:g}")
        never = "" if ra is None else f" ({ra['never']})"
        lines.append(f"| {name} | {_num3(v['f_score'])} | {_num3(v['precision'])} | {_num3(v['recall'])} | "
                     f"{_num3(v['threshold'])} | {adq} ({q['adq_sequences']}) | {med}{never} | {v['sequences']} |")
    over = [n for n, lt in rows.items() if isinstance(lt["vot_lt"]["recall"], float) and lt["vot_lt"]["recall"] > 1]
    if over:
        lines.append(f"\nRecall above 1 ({', '.join(over)}): the toolkit counts an empty prediction on an absent frame "
                     "as overlap 1 in the recall's sum but not in its count of visible frames (votchallenge/toolkit "
                     "issue 122, open): results with empty predictions (not ettrack's VOT-LT trajectory, a box every "
                     "frame) were scored; kept, to stay the toolkit's figure.")
    return lines


def _plain(v):
    """A number or list of numbers as plain JSON: NaN as None, +-inf as ``"inf"`` / ``"-inf"``."""
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


def _num3(v: float | str | None) -> str:
    return "n/a" if v is None else (v if isinstance(v, str) else f"{v:.3f}")


def reacquire_summary(c: ReacquireCounts) -> dict:
    """The pooled re-acquisition figures as plain JSON (inf as the string ``"inf"``, NaN as ``None``)."""
    def num(v: float) -> float | str | None:
        return None if math.isnan(v) else ("inf" if math.isinf(v) else v)

    return {"median_frames": num(c.median_frames), "stretches": len(c.reacquire_frames), "never": c.never,
            "frames": [num(f) for f in c.reacquire_frames], "reacquisitions": c.reacquisitions,
            "false_reacquisitions": c.false_reacquisitions, "losses": c.losses,
            "false_per_loss": num(c.false_share), "absent_frames": c.absent_frames,
            "lost_on_absent": c.lost_on_absent, "lost_share": num(c.lost_share)}


def reacquire_lines(trackers: list[TrackerScores]) -> list[str]:
    """The Markdown section on re-acquisition after absence (empty when no tracker has anything to count)."""
    rows = [t for t in trackers if t.reacquire is not None]
    if not rows:
        return []
    lines = ["\n## Re-acquisition after absence\n",
             "Per absence stretch: frames from the target fully back in view to the first frame with IoU > 0.5 "
             "(median; never: not re-acquired); false re-acquisitions (a re-detection whose box centre is off the "
             "target) per loss (an onset of `lost`); the share of absent frames reported `lost`. Pooled over the "
             "sequences with absence labels (docs/redetect.md).", "",
             "| tracker | re-acquire (median frames, never) | false re-acq / losses | lost on absent | stretches |",
             "|---|---|---|---|---|"]
    for t in rows:
        c = t.reacquire
        med = "n/a" if math.isnan(c.median_frames) else f"{c.median_frames:g}"
        lost = "n/a" if math.isnan(c.lost_share) else f"{c.lost_share:.2f}"
        lines.append(f"| {t.name} | {med} ({c.never}) | {c.false_reacquisitions} / {c.losses} | {lost} | "
                     f"{len(c.reacquire_frames)} |")
    return lines


def _finite(d: dict) -> dict:
    """NaN (undefined precision/recall) as ``None``: plain JSON has no NaN."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def lost_lines(trackers: list[TrackerScores]) -> list[str]:
    """The Markdown section on the lost-target signal (empty when no tracker has anything to score)."""
    rows = [(t, t.lost_summary()) for t in trackers]
    rows = [(t, s) for t, s in rows if s is not None]
    if not rows:
        return []
    params = next((t.status_params for t, _ in rows if t.status_params is not None), None)
    quantity = f", quantity {params.quantity}" if params and params.quantity != "score" else ""
    how = (f" (lost_below {params.lost_below:g}, track_above {params.track_above:g}, frames {params.frames}"
           f"{quantity})" if params else "")
    lines = ["\n## Lost-target signal vs absence\n",
             f"The `lost` status{how}, derived from each frame's stored score (or, with re-detection, as the "
             "tracker stored it), against the frames where the "
             "dataset marks the target absent (LaSOT full_occlusion / out_of_view, GOT-10k absence); frame 0 "
             "left out, frames pooled over the sequences. The thresholds depend on the weights.", "",
             "| tracker | precision | recall | lost, absent | lost, present | not lost, absent | absent frames | "
             "frames | sequences |", "|---|---|---|---|---|---|---|---|---|"]
    for t, s in rows:
        lines.append(f"| {t.name} | {_ratio(s['precision'])} | {_ratio(s['recall'])} | {s['tp']} | {s['fp']} | "
                     f"{s['fn']} | {s['tp'] + s['fn']} | {s['n']} | {s['sequences']} |")
    for t, s in rows:
        if s["without_labels"] or s["without_scores"]:
            lines.append(f"\n{t.name}: left out {s['without_labels']} sequence(s) without absence labels and "
                         f"{s['without_scores']} without a score file.")
    return lines


def _ratio(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def _fmt(v: float | None, pct: bool = True) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return f"{100 * v:.1f}" if pct else f"{v:.1f}"


def attribute_table(trackers: list[TrackerScores], tags: dict[str, list[str]]) -> list[dict]:
    """AUC per sequence-level attribute (OTB/LaSOT style), one row per attribute."""
    all_tags = sorted({t for ts in tags.values() for t in ts})
    rows = []
    for tag in all_tags:
        row: dict = {"attribute": tag, "sequences": sum(tag in ts for ts in tags.values())}
        for tr in trackers:
            vals = [s.auc for s in tr.scores if tag in tags.get(s.name, []) and s.evaluable]
            row[tr.name] = float(np.mean(vals)) if vals else None
        rows.append(row)
    return rows


def write_report(out_dir: Path, dataset: str, trackers: list[TrackerScores], failures: list[tuple[str, str]],
                 tags: dict[str, list[str]] | None = None, cluster: dict | None = None) -> dict:
    """Write summary.{md,json}, per_sequence.{md,json}, success.png and precision.png into ``out_dir``.

    ``cluster``: the per-node counts of the results that came from a Ray cluster
    (:func:`~.ray_runner.merge_cluster_record`), kept in summary.json. Each file is written atomically: a reader
    sees the old report or the new one."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries = {t.name: t.summary() for t in trackers}
    mode = next((s.get("mode") for s in summaries.values() if "mode" in s), "pysot")
    lines = [f"# {dataset}: one-pass evaluation ({mode} conventions)", ""]
    if mode == "got10k":
        lines += ["| tracker | AO | SR0.5 | SR0.75 | FPS | sequences |", "|---|---|---|---|---|---|"]
        for name, s in summaries.items():
            lines.append(f"| {name} | {_fmt(s.get('ao'))} | {_fmt(s.get('sr50'))} | {_fmt(s.get('sr75'))} | "
                         f"{_fmt(s['fps'], pct=False)} | {s['n_sequences']} |")
    else:
        lines += ["| tracker | success AUC | precision@20px | norm. precision@0.2 | FPS | sequences |",
                  "|---|---|---|---|---|---|"]
        for name, s in summaries.items():
            lines.append(f"| {name} | {_fmt(s.get('auc'))} | {_fmt(s.get('precision'))} | "
                         f"{_fmt(s.get('norm_precision'))} | {_fmt(s['fps'], pct=False)} | {s['n_sequences']} |")
    lines.append("")
    lines.append("Figures in percent. FPS: frames / tracking seconds from the result time files (n/a without them).")
    for name, s in summaries.items():
        if s["missing"]:
            lines.append(f"\n{name}: no result for {len(s['missing'])} sequence(s): {', '.join(s['missing'])}")
    if failures:
        lines.append("\n## Failed sequences\n")
        lines += [f"* {name}: {reason}" for name, reason in failures]
    attr_rows = attribute_table(trackers, tags or {}) if tags and any(tags.values()) else []
    if attr_rows:
        lines += ["\n## Success AUC per attribute\n",
                  "| attribute | sequences | " + " | ".join(t.name for t in trackers) + " |",
                  "|---|---|" + "---|" * len(trackers)]
        for r in attr_rows:
            lines.append(f"| {r['attribute']} | {r['sequences']} | " + " | ".join(_fmt(r[t.name]) for t in trackers) + " |")
    lines += lost_lines(trackers)
    lines += reacquire_lines(trackers)
    lines += longterm_lines(summaries)

    per_seq = {t.name: [_with_lost(s.summary(), t.lost.get(s.name)) for s in t.scores] for t in trackers}
    figure = "AO" if mode == "got10k" else "AUC"  # the column holds the mode's headline figure
    seq_lines = ["# Per-sequence results", "", "| sequence | " + " | ".join(f"{t.name} {figure}" for t in trackers) + " |",
                 "|---|" + "---|" * len(trackers)]
    names = sorted({s.name for t in trackers for s in t.scores})
    by = {t.name: {s.name: s for s in t.scores} for t in trackers}
    for n in names:
        seq_lines.append(f"| {n} | " + " | ".join(
            _fmt(by[t.name][n].ao if mode == "got10k" else by[t.name][n].auc) if n in by[t.name] else "-"
            for t in trackers) + " |")

    plots = write_plots(out_dir, dataset, trackers, summaries, mode)
    if plots is None:
        lines.append("\nPlots skipped: matplotlib is not installed (pip install 'ettrack[plot]').")
    else:
        lines.append("\n" + " ".join(f"![{p.stem}]({p.name})" for p in plots))
    report = {"dataset": dataset, "mode": mode, "trackers": summaries, "failed": [list(f) for f in failures],
              "attributes": attr_rows, "plots": [p.name for p in plots or []]}
    if cluster is not None:
        report["cluster"] = cluster
        lines.append(f"\nTracked on a Ray cluster of {len(cluster['nodes'])} node(s) at {cluster['address']}: "
                     "per-node counts in summary.json.")
    write_atomic(out_dir / "summary.md", "\n".join(lines) + "\n")
    write_atomic(out_dir / "summary.json", json.dumps(report, indent=2, default=_json_default) + "\n")
    write_atomic(out_dir / "per_sequence.md", "\n".join(seq_lines) + "\n")
    write_atomic(out_dir / "per_sequence.json", json.dumps(per_seq, indent=2, default=_json_default) + "\n")
    return report


def _with_lost(summary: dict, counts: LostCounts | None) -> dict:
    if counts is not None:
        summary["lost_vs_absent"] = _finite(counts.to_dict())
    return summary


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def write_plots(out_dir: Path, dataset: str, trackers: list[TrackerScores], summaries: dict, mode: str) -> list[Path] | None:
    """Success and precision plots, one curve per tracker, the AUC / precision in the legend, as in the papers."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    paths = []
    specs = [
        ("success", SUCCESS_THRESHOLDS, "success_curve", "Overlap threshold", "Success rate",
         f"Success plots of OPE on {dataset}", lambda s: s["auc"], "AUC"),
        ("precision", PRECISION_THRESHOLDS, "precision_curve", "Location error threshold (px)", "Precision",
         f"Precision plots of OPE on {dataset}", lambda s: s["precision"], "P@20"),
        ("norm_precision", NORM_PRECISION_THRESHOLDS, "norm_precision_curve", "Normalized location error threshold",
         "Normalized precision", f"Normalized precision plots of OPE on {dataset}", lambda s: s["norm_precision"],
         "P_norm@0.2"),
    ]
    for stem, x, key, xlabel, ylabel, title, score, label in specs:
        fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
        ranked = sorted((s for s in summaries.items() if key in s[1]), key=lambda kv: -np.nan_to_num(score(kv[1])))
        for name, s in ranked:
            ax.plot(x, s[key], linewidth=2, label=f"{name} [{label} {100 * score(s):.1f}]")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(0, 1.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left" if stem == "success" else "lower right", fontsize=9)
        fig.tight_layout()
        path = out_dir / f"{stem}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        paths.append(path)
    return paths
