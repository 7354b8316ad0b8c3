"""``ettrack-eval``: track a dataset with the ONNX tracker and report the toolkits' one-pass metrics.

    ettrack-eval --onnx OUT --dataset DIR --format otb --results RESULTS
    ettrack-eval --results-only --dataset DIR --format otb --results RESULTS --compare SiamFC=/path/SiamFC
    ettrack-eval --onnx OUT ... --peer nanotrack=PEERS_DIR --peer vittrack=PEERS_DIR
    ettrack-eval --onnx OUT ... --ray auto        # one Ray task per sequence over a cluster (ettrack[ray])

docs/eval.md has the formats, metrics and report; docs/cluster.md the cluster.

``--peer`` also tracks the dataset with OpenCV's NanoTrack / VitTrack
(:mod:`.peers`) into ``RESULTS/<kind>/`` and reports them beside ours.

Results go to ``RESULTS/<--name>/`` in the toolkit's layout; the report
(summary.md/json, per_sequence.md/json, success/precision plots) to ``RESULTS/``,
for every tracker with results there (those tracked now, earlier runs', the
peers') and the ``--compare`` folders.
Where the dataset marks absent frames (LaSOT full_occlusion/out_of_view,
GOT-10k absence, the generated absence clips), the report adds how well the
``lost`` status predicts them (``--lost-below/--track-above/--status-frames``)
and, per absence stretch, how the tracker re-acquires the target
(:mod:`.reacquire`; ``--redetect`` searches the frame for a lost target).
``--ray`` tracks each sequence as a Ray task (:mod:`.ray_runner`): the same
result files and report as a local run, plus per-node counts in summary.json
(kept across resumed runs: merged per sequence).
``--results`` is an output path as the other tools' are: its parent folder
must exist (``--mkdirs`` creates it), the folder itself is ettrack-eval's to
create and fill. Our tracker's folder records the status rule it tracked with
(:class:`~.evaluate.TrackingRule`); a resume under another rule is refused,
and every folder with a record is scored by its rule.
Exit codes: 0 all sequences evaluated; 2 bad input (also: Ray not installed,
no cluster at the address, a resume under another status rule); 3 some sequences failed (named in the report; the
others were evaluated); 4 the Ray cluster was lost mid-run (the sequences
finished before are written: rerun to resume).
"""

from __future__ import annotations

import json
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import click
import cv2
import numpy as np
from tqdm import tqdm

from ettrack.common.errors import EttrackError, InputError
from ettrack.common.params import StatusParams
from ettrack.runtime.cli_options import (
    backend_options,
    check_output_folders,
    mkdirs_option,
    progress_option,
    redetect_options,
    status_options,
    status_options_given,
    status_over,
    status_params,
    verify_option,
    version_option,
)
from ettrack.runtime.manifest import load_manifest
from ettrack.runtime.session import load_backend
from ettrack.runtime.status import status_sequence
from ettrack.runtime.tracker import manifest_status

from .datasets import FORMATS, load_dataset
from .evaluate import EttrackFactory, PeerFactory, ResultLayout, claim_rule, run_sequences
from .longterm import VOT_RESULTS_DIR, LongtermSequence, longterm_trajectory, write_vot_trajectories
from .metrics import default_mode, evaluate_sequence, lost_vs_absent
from .peers import parse_peer
from .reacquire import ReacquireCounts, reacquire_counts
from .report import TrackerScores, write_report

EXIT_PARTIAL = 3


def _image_size(seq) -> tuple[int, int] | None:
    """(W, H) of the first frame, the got10k toolkit's clip bound (meta 'resolution').

    A full decode: the IMREAD_REDUCED_* modes round odd sizes (101 px -> 102 for JPEG, 100 for PNG)."""
    img = cv2.imread(str(seq.frames[0]), cv2.IMREAD_GRAYSCALE) if seq.frames else None
    return None if img is None else (img.shape[1], img.shape[0])


def score_tracker(name: str, layout: ResultLayout, sequences, mode: str,
                  failed: frozenset[str] = frozenset(), status: StatusParams | None = None,
                  ) -> tuple[TrackerScores, list[tuple[str, str]]]:
    """Evaluate one tracker's stored results; sequences with unusable results are returned as failures.

    Where a sequence marks absent frames, the ``lost`` status is counted
    against them and the re-acquisition figures (:mod:`.reacquire`) are
    pooled: the statuses the tracker stored (re-detection, another status
    quantity: they steered the tracking) where there are, else derived from
    the stored scores (``status``: thresholds, default ``StatusParams()``;
    only a ``"score"`` quantity can be derived from them). Where the scores
    are stored too, the sequence is also scored by the long-term measures
    (:mod:`.longterm`: the scores as confidences, ``lost`` as no prediction).
    """
    status = status or StatusParams()
    scores, missing, failures = [], [], []
    lost, no_labels, no_scores = {}, 0, 0
    reacquire: ReacquireCounts | None = None
    longterm: list[LongtermSequence] = []
    frames = seconds = 0.0
    for seq in sequences:
        try:
            pred, times = layout.read(seq.name)
        except EttrackError:
            if f"{name}/{seq.name}" not in failed:  # already reported with its reason
                missing.append(seq.name)
            continue
        if len(pred) != len(seq.frames):
            failures.append((f"{name}/{seq.name}", f"result has {len(pred)} boxes, the sequence {len(seq.frames)} frames"))
            continue
        size = _image_size(seq) if mode == "got10k" else None
        seq_scores = evaluate_sequence(pred, seq.ground_truth, mode, visible=seq.visible, image_size=size,
                                       name=seq.name)
        scores.append(seq_scores)
        if times is not None and len(times) == len(pred):
            frames += len(times)
            seconds += float(np.sum(times))
        visible = seq.visible
        if visible is None:
            no_labels += 1
            continue
        stored = layout.read_statuses(seq.name)
        statuses, reacquired = stored if stored is not None and len(stored[0]) == len(pred) else (None, None)
        track_scores = layout.read_scores(seq.name)
        if track_scores is not None and len(track_scores) != len(pred):
            track_scores = None
        if statuses is None and status.quantity == "score" and track_scores is not None:
            statuses = status_sequence(track_scores, status)
        if statuses is None:
            no_scores += 1
            continue
        lost[seq.name] = lost_vs_absent(statuses, ~visible)[2]
        wh = _image_size(seq)
        if wh is not None:
            counts = reacquire_counts(pred, seq_scores.ious, seq.ground_truth, ~visible, statuses, reacquired, wh)
            reacquire = counts if reacquire is None else reacquire + counts
            if track_scores is not None:  # the long-term scores read a confidence every frame
                trajectory = longterm_trajectory(pred, track_scores, statuses)
                longterm.append(trajectory.sequence(seq.name, seq.ground_truth, ~visible, wh))
    fps = frames / seconds if seconds > 0 else None
    return TrackerScores(name, scores, fps, missing, lost, status, no_labels, no_scores, reacquire,
                         longterm), failures


def scoring_status(layout: ResultLayout, status: StatusParams) -> StatusParams:
    """The thresholds ``layout``'s results are scored with: the rule they were tracked with where the folder
    records one (:meth:`ResultLayout.read_rule`), else ``status`` (the command line's: peers, other tools, 0.3)."""
    rule = layout.read_rule()
    return status if rule is None else rule.status


def check_results_folder(results_dir: Path, mkdirs: bool) -> None:
    """``--results`` follows the output rule of every tool (:func:`check_output_folders`): its parent exists, or
    is created with ``--mkdirs``; the folder itself, which ettrack-eval fills, is created as an output file would
    be. An existing file there is refused before any work."""
    check_output_folders({"--results": results_dir}, mkdirs)
    if results_dir.exists() and not results_dir.is_dir():
        raise InputError(f"cannot write --results {results_dir}: it is a file, not a folder")


def _parse_compare(values: tuple[str, ...], style: str) -> dict[str, ResultLayout]:
    out = {}
    for v in values:
        name, sep, path = v.partition("=")
        if not sep or not name or not path:
            raise InputError(f"--compare takes NAME=DIR, got {v!r}")
        p = Path(path)
        if not p.is_dir():
            raise InputError(f"--compare {name}: {p} is not a folder of results")
        out[name] = ResultLayout(p.parent, p.name, style)
    return out


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--onnx", "onnx_dir", type=click.Path(path_type=Path), help="ettrack-export folder (not needed with --results-only).")
@click.option("--dataset", "dataset_dir", required=True, type=click.Path(path_type=Path), help="Dataset root folder.")
@click.option("--format", "fmt", required=True, type=click.Choice(FORMATS, case_sensitive=False), help="Dataset layout.")
@click.option("--results", "results_dir", required=True, type=click.Path(path_type=Path), help="Results and report folder.")
@click.option("--name", default="ettrack", show_default=True, help="Tracker name (results sub-folder, legend).")
@click.option("--sequences", help="Comma-separated sequence names (default: all).")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Tracking processes.")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, help="Inference threads per process.")
@backend_options
@click.option("--force", is_flag=True, help="Re-track sequences that already have results.")
@click.option("--results-only", is_flag=True, help="Only evaluate existing results.")
@click.option("--compare", multiple=True, metavar="NAME=DIR", help="Another tracker's result folder to evaluate beside ours.")
@click.option("--peer", "peers", multiple=True, metavar="KIND=PATH",
              help="Also track with OpenCV's nanotrack=DIR or vittrack=PATH (../shared/peers) and report it beside ours.")
@click.option("--ray", "ray_address", is_flag=False, flag_value="", default=None, metavar="ADDRESS",
              help="Track on a Ray cluster, one task per sequence taking --threads CPUs: HOST:PORT of a head, "
                   "'auto' (the cluster this machine belongs to), 'local', or no value: Ray's default (RAY_ADDRESS, "
                   "else the cluster started here, else a local Ray for this run). Needs pip install 'ettrack[ray]'.")
@click.option("--vot-results", is_flag=True,
              help="Also write each scored tracker's long-term trajectories (its score as the confidence every "
                   "frame, no prediction where lost) in the vot-toolkit's layout, RESULTS/vot_results/<tracker>/"
                   "longterm/<seq>/<seq>_001.txt + _001_confidence.value: a workspace's results/ folder.")
@mkdirs_option
@progress_option
@status_options
@redetect_options
@verify_option
@version_option("ettrack-eval")
def main(onnx_dir, dataset_dir, fmt, results_dir, name, sequences, workers, threads, backend, precision, force,
         results_only, compare, peers, ray_address, vot_results, mkdirs, no_progress, lost_below, track_above, status_frames,
         status_quantity, redetect, redetect_budget, no_verify) -> None:
    """Run ettrack over a benchmark dataset and report success/precision (or AO/SR) with plots."""
    fmt = fmt.lower()
    runner = None
    try:
        if ray_address is not None and workers != 1:
            raise InputError("--workers counts local processes; with --ray the cluster's CPUs set how many "
                             "sequences run at once (each task takes --threads CPUs)")
        style = "got10k" if fmt == "got10k" else "pysot"
        # ours: the export's recorded thresholds, with the status options given in their place (None: none given)
        # (a missing export is reported where it is loaded, after the dataset)
        has_manifest = onnx_dir is not None and (Path(onnx_dir) / "manifest.json").is_file()
        recorded = manifest_status(load_manifest(onnx_dir, verify_files=False)) if has_manifest else None
        own = status_over(recorded, lost_below, track_above, status_frames, status_quantity) if recorded else None
        status = status_params(lost_below, track_above, status_frames, status_quantity)  # peers, other tools
        ours_status = own or recorded or status  # what our tracker runs with (its folder without a record: 0.3)
        if redetect and (onnx_dir is None or results_only):
            raise InputError("--redetect is an option of tracking with our tracker: give --onnx OUTDIR, without "
                             "--results-only (the report reads the statuses stored with the results)")
        others = _parse_compare(compare, style)
        peer_specs = [parse_peer(v) for v in peers]
        if len({p.kind for p in peer_specs}) != len(peer_specs):
            raise InputError("each --peer kind may be given once")
        if any(p.kind == name for p in peer_specs):
            raise InputError(f"--name {name!r} is also a peer's name; choose another")
        if vot_results and name == VOT_RESULTS_DIR:
            raise InputError(f"--name {name!r} is the folder --vot-results writes; choose another")
        if not results_only and onnx_dir is None and not peer_specs:
            raise InputError("give --onnx OUTDIR (or --peer, or --results-only to evaluate existing results)")
        names = [s.strip() for s in sequences.split(",") if s.strip()] if sequences else None
        load = load_dataset(dataset_dir, fmt, names)
        mode = default_mode(fmt)
        failures = [(f.name, f.reason) for f in load.failures]
        if not results_only:
            check_results_folder(results_dir, mkdirs)  # before any tracking
        ours = ResultLayout(results_dir, name, style)
        factory = None
        if not results_only and onnx_dir is not None:
            factory = EttrackFactory(str(onnx_dir), threads, precision, backend,
                                     verify=ray_address is not None and not no_verify, status=own,
                                     redetect_budget=redetect_budget if redetect else None)
            claim_rule(ours, factory.rule(), record=False)  # a resume under another rule: refused now, not later
        for f in load.failures:
            click.echo(f"ettrack-eval: warning: sequence {f.name}: {f.reason}", err=True)
        peer_layouts = {p.kind: ResultLayout(results_dir, p.kind, style) for p in peer_specs}
        tracked = {} if results_only else {**({name: ours} if onnx_dir is not None else {}), **peer_layouts}
        # The report covers every tracker with results in RESULTS/ for these sequences (an earlier run's, another
        # --name, the peers), not only those tracked now: rewriting it never drops a tracker whose results stay.
        # First this run's trackers (--results-only: --name and the --peer kinds, where they have results).
        stored = stored_trackers(results_dir, style, load.sequences, exclude=set(others))
        first = tracked or {t: stored[t] for t in (name, *peer_layouts) if t in stored}
        layouts = {**first, **{t: lay for t, lay in stored.items() if t not in first}, **others}
        if not layouts:
            raise InputError(f"nothing to evaluate: no results in {results_dir} for these sequences and no --compare")
        earlier_cluster = read_cluster_record(results_dir)
        locally_tracked: set[str] = set()  # "tracker/sequence" tracked here without Ray (the cluster record drops them)
        with ExitStack() as stack:
            if not results_only and ray_address is not None:
                from .ray_runner import RayRunner  # Ray is imported only here

                runner = stack.enter_context(RayRunner(ray_address or None, threads=threads,
                                                       log=lambda m: click.echo(m, err=True)))
            if factory is not None:
                # Fail fast (a missing variant or extra, bf16 on a CPU without it), and check a backend/precision new
                # to this export once, here, before any worker loads it. On a cluster each worker checks again:
                # the record is per CPU, and the nodes' CPUs need not be this one.
                load_backend(onnx_dir, backend, precision, threads=threads, verify=not no_verify,
                             notify=lambda m: click.echo(f"ettrack-eval: {m}", err=True))
                failures += track_all(factory, name, load.sequences, ours, workers, force, mode, not no_progress,
                                      runner, locally_tracked)
            for spec in [] if results_only else peer_specs:
                failures += track_all(PeerFactory(spec), spec.kind, load.sequences, peer_layouts[spec.kind], workers,
                                      force, mode, not no_progress, runner, locally_tracked)
        scored = []
        given = bool(status_options_given())
        for tname, layout in layouts.items():
            # a folder recording its rule (ours, tracked now or before) is scored with the thresholds it tracked with
            fallback = ours_status if tname == name and onnx_dir is not None else status
            tstatus = scoring_status(layout, fallback)
            if given and tname not in tracked and tstatus != fallback:
                click.echo(f"ettrack-eval: note: {tname} is scored with the status rule it was tracked with "
                           f"({layout.rule_path()}), not the options given", err=True)
            ts, fails = score_tracker(tname, layout, load.sequences, mode, frozenset(n for n, _ in failures), tstatus)
            scored.append(ts)
            failures += fails
        tags = {s.name: list(s.tags) for s in load.sequences}
        current = runner.node_summary() if runner is not None else None
        cluster = None
        if current is not None or earlier_cluster is not None:
            from .ray_runner import describe_nodes, merge_cluster_record

            if current is not None:
                for line in describe_nodes(current):
                    click.echo(line, err=True)
            cluster = merge_cluster_record(earlier_cluster, current, retracked=locally_tracked)
        write_report(results_dir, dataset_dir.name, scored, failures, tags, cluster=cluster)
        if vot_results:
            write_vot_results(results_dir, scored)
    except EttrackError as e:
        click.echo(f"ettrack-eval: error: {e}", err=True)
        sys.exit(e.exit_code)
    click.echo((results_dir / "summary.md").read_text())
    click.echo(f"report: {results_dir / 'summary.md'}")
    if failures:
        click.echo(f"ettrack-eval: {len(failures)} sequence(s) failed: {', '.join(n for n, _ in failures)}", err=True)
        sys.exit(EXIT_PARTIAL)


def write_vot_results(results_dir: Path, scored: list[TrackerScores]) -> None:
    """``--vot-results``: each tracker's long-term trajectories, as scored, in the toolkit's layout (a workspace's
    ``results/``): the VOT-LT one (a box every frame) in ``<tracker>/longterm/<seq>/``, the VOTS one (empty where
    lost) in ``<tracker>/baseline/<seq>/``; a folder that cannot be written is an :class:`InputError`."""
    root = results_dir / VOT_RESULTS_DIR
    written = 0
    for ts in scored:
        for seq in ts.longterm:
            try:
                write_vot_trajectories(root, ts.name, seq)
            except OSError as e:
                raise InputError(f"cannot write --vot-results into {root}: {e.strerror or e}") from None
            written += 1
    note = "" if written else " (none: no sequence with absence labels and stored scores)"
    click.echo(f"ettrack-eval: {written} long-term trajectory(ies) in {root}{note}", err=True)


def track_all(factory, tracker_name: str, sequences, layout: ResultLayout, workers: int, force: bool, mode: str,
              progress: bool, runner=None, tracked_here: set[str] | None = None) -> list[tuple[str, str]]:
    """Track every sequence with ``factory()``'s tracker (resuming), one bar over sequences with the running AUC.

    With a :class:`~.ray_runner.RayRunner` the sequences are Ray tasks and the bar adds the cluster's
    frames per second and the time left from the frames left. Without one, ``tracked_here`` collects the
    ``tracker/sequence`` names written by this run."""
    by_name = {s.name: s for s in sequences}
    failures, aucs = [], []
    skipped = 0
    t0 = time.perf_counter()
    with tqdm(total=len(sequences), unit="seq", disable=not progress, file=sys.stderr, dynamic_ncols=True,
              desc=tracker_name) as bar:
        runs = (runner.run(factory, sequences, layout, force=force) if runner is not None
                else run_sequences(factory, sequences, layout, workers=workers, force=force))
        for run in runs:
            skipped += run.skipped
            if run.error:
                failures.append((f"{tracker_name}/{run.name}", run.error))
                click.echo(f"ettrack-eval: warning: sequence {run.name}: {run.error}", err=True)
            else:
                if runner is None and not run.skipped and tracked_here is not None:
                    tracked_here.add(f"{tracker_name}/{run.name}")
                seq = by_name[run.name]
                aucs.append(evaluate_sequence(run.boxes, seq.ground_truth, mode, visible=seq.visible).auc)
                finite = [a for a in aucs if np.isfinite(a)]
                postfix = runner.progress.postfix() if runner is not None else {}
                if finite:
                    postfix["auc"] = f"{100 * np.mean(finite):.1f}"
                bar.set_postfix(postfix, refresh=False)
            bar.update(1)
    failed = f", failed {len(failures)}" if failures else ""
    note = f" ({skipped} already done, skipped; --force re-tracks them)" if skipped else ""
    click.echo(f"{tracker_name}: tracked {len(sequences) - skipped - len(failures)} sequence(s){failed} in "
               f"{time.perf_counter() - t0:.1f} s{note}", err=True)
    return failures


def stored_trackers(results_dir: Path, style: str, sequences, exclude: set[str] = frozenset()) -> dict[str, ResultLayout]:
    """Every folder of RESULTS/ holding a result file of at least one of these sequences, by name (sorted).

    A folder of another dataset's results, or of none, is left out, so is a hidden one."""
    if not results_dir.is_dir():
        return {}
    out = {}
    for d in sorted(p for p in results_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if d.name in exclude:
            continue
        layout = ResultLayout(results_dir, d.name, style)
        if any(layout.boxes_path(s.name).is_file() for s in sequences):
            out[d.name] = layout
    return out


def read_cluster_record(results_dir: Path) -> dict | None:
    """The ``cluster`` record of the report already in RESULTS/ (an earlier ``--ray`` run), or ``None``."""
    try:
        report = json.loads((results_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    cluster = report.get("cluster") if isinstance(report, dict) else None
    return cluster if isinstance(cluster, dict) else None


if __name__ == "__main__":
    main()
