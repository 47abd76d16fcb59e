"""``mocap2anim batch``: many takes from one TOML file, on a local process pool or a Dask cluster.

A batch file (``examples/batch.toml`` is documented line by line)::

    [defaults]                 # shared by every take; a take's own keys win
    output_dir = "out"
    head = "fiducial"
    marker_size_m = 0.035
    export = [{output = "{name}.usda", fps = "24", map = "fap", rig = "../rigs/head_rig.usda"}]

    [[take]]
    input = "demo/demo.mp4"    # a video, an image, a folder, or a glob (one take per match)

A take with ``chunk_frames = N`` (and ``chunk_overlap``, default 30 frames) is split into chunks of N
frames tracked in parallel, each starting ``chunk_overlap`` frames early so that the trackers have
re-acquired, and stitched so that every source frame appears exactly once.

Relative paths resolve against the batch file's folder. Each take writes ``{output_dir}/{name}.json``
and its exports; ``{name}`` is the input's stem. A take whose take file records the same input and
options hash, and whose outputs exist, is skipped. One failing take never stops the others; the exit
code is non-zero when any failed.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import InputError, Mocap2AnimError
from .export.take_export import SPEC_KEYS as EXPORT_KEYS       # one list with the command line's

__all__ = ["Job", "load_batch", "run_job", "run_batch", "summary_table", "TRACK_KEYS", "EXPORT_KEYS"]

TRACK_KEYS = ("head", "camera", "fiducial_dict", "marker_id", "marker_size_m", "tag_board", "face_markers",
              "marker_mode", "pupils", "landmarks", "images_fps", "head_rig_m", "head_colour", "head_ranges",
              "face_labels",
              "autorotate", "deinterlace", "field_rate")
PATH_KEYS = ("camera", "tag_board", "face_markers", "head_ranges", "face_labels")


@dataclass(frozen=True)
class Job:
    """One take of a batch: everything a worker needs (plain data, so it pickles to any process)."""

    name: str
    input: str
    take_path: str
    track: dict
    exports: tuple[dict, ...] = ()
    force: bool = False
    frames: tuple[int, int] | None = None          # a chunk: track frames track_from..own_stop
    part_of: str | None = None                     # the whole take's name, for a chunk
    chunks: tuple[tuple[int, int, int], ...] = ()  # all (track_from, start, stop) of the whole take
    final: "Job | None" = None                     # the whole take (its take path and exports)


def _resolve(base: Path, value: str | None) -> str | None:
    if value is None or value == "":
        return None
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else (base / p))


def load_batch(path: str | os.PathLike, force: bool = False) -> list[Job]:
    """Read a batch file into jobs.

    Raises
    ------
    InputError
        Naming the take entry and the key that is wrong.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"batch file {str(path)!r} does not exist")
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"batch file {str(path)!r} is not valid TOML ({exc})") from None
    base = p.parent.absolute()
    defaults = doc.get("defaults", {})
    takes = doc.get("take")
    if not isinstance(takes, list) or not takes:
        raise InputError(f"batch file {str(path)!r} lists no [[take]] entries")
    jobs: list[Job] = []
    for i, entry in enumerate(takes):
        where = f"take[{i}]"
        if not isinstance(entry, dict) or "input" not in entry:
            raise InputError(f"batch file {str(path)!r}: {where} needs an input")
        merged = {**defaults, **entry}
        unknown = set(merged) - set(TRACK_KEYS) - {"input", "name", "export", "output_dir", "chunk_frames",
                                                   "chunk_overlap"}
        if unknown:
            raise InputError(f"batch file {str(path)!r}: {where} has unknown key(s) {sorted(unknown)}")
        out_dir = Path(_resolve(base, merged.get("output_dir")) or base)
        pattern = _resolve(base, merged["input"])
        if pattern is None:
            raise InputError(f"batch file {str(path)!r}: {where}.input is empty")
        inputs = sorted(glob.glob(pattern)) if glob.has_magic(pattern) else [pattern]
        if not inputs:
            raise InputError(f"batch file {str(path)!r}: {where}.input {merged['input']!r} matches nothing")
        for inp in inputs:
            name = str(merged["name"]) if len(inputs) == 1 and merged.get("name") else Path(inp).stem
            track = {k: merged[k] for k in TRACK_KEYS if k in merged and merged[k] != ""}
            for k in PATH_KEYS:
                if k in track:
                    track[k] = _resolve(base, track[k])
            if "head_rig_m" in track:
                track["head_rig_m"] = tuple(track["head_rig_m"])
            exports = []
            for j, ex in enumerate(merged.get("export", [])):
                bad = set(ex) - set(EXPORT_KEYS)
                if bad or "output" not in ex:
                    raise InputError(f"batch file {str(path)!r}: {where}.export[{j}] needs 'output' and "
                                     f"takes only {', '.join(EXPORT_KEYS)} (found {sorted(ex)})")
                spec = {**ex, "output": str(out_dir / ex["output"].format(name=name)),
                        "rig": _resolve(base, ex.get("rig"))}
                _export_spec(spec, f"batch file {str(path)!r}: {where}.export[{j}]")       # checked now
                exports.append(spec)
            whole = Job(name, inp, str(out_dir / f"{name}.json"), track, tuple(exports), force)
            chunk = merged.get("chunk_frames")
            if chunk:
                jobs += _chunk_jobs(whole, int(chunk), int(merged.get("chunk_overlap", 30)), where, path)
            else:
                jobs.append(whole)
    names = [j.take_path for j in jobs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"batch file {str(path)!r}: two takes would write {dup[0]!r}; give them names")
    return jobs


def _chunk_jobs(whole: Job, chunk: int, overlap: int, where: str, path) -> list[Job]:
    """One long take as chunk jobs (a single job when it is short or not a video)."""
    from .chunks import chunk_ranges
    from .frames import open_frames

    try:
        with open_frames(whole.input) as src:
            count = src.count_frames() if src.kind == "video" else 0
    except Mocap2AnimError:
        return [whole]            # the worker reports the bad input
    if count <= chunk:
        return [whole]
    ranges = tuple(chunk_ranges(count, chunk, overlap))
    out = Path(whole.take_path)
    track = dict(whole.track)
    if track.get("face_markers"):
        track["face_markers"] = _calibrated_layout(whole, out.with_name(f".{out.stem}.layout.json"))
    return [Job(f"{whole.name}[{start}:{stop}]", whole.input, str(out.with_name(f".{out.stem}.part{k}.npz")),
                track, (), whole.force, (track_from, stop), whole.name, ranges, whole)
            for k, (track_from, start, stop) in enumerate(ranges)]


def _calibrated_layout(whole: Job, path: Path) -> str:
    """Calibrate the facial-marker ranges once, on the take's first frames, for all its chunks (a chunk
    may start where a marker is hidden)."""
    from dataclasses import asdict

    from .frames import open_frames
    from .markers.face_tracker import FaceMarkerTracker
    from .markers.layout import load_layout
    from .track import Warmup

    layout = load_layout(whole.track["face_markers"])
    mode = whole.track.get("marker_mode") or layout.mode or "colour"
    tracker = FaceMarkerTracker(layout, mode)
    if not tracker.needs_warmup:
        return whole.track["face_markers"]
    warmup = Warmup(tracker)
    with open_frames(whole.input) as src:
        for f in src:
            if warmup.add(None, f.image) is not None:
                break
        else:
            warmup.finish()
    classes = tracker.classes
    assert classes is not None, "warm_up sets the classes"
    doc = json.loads(Path(whole.track["face_markers"]).read_text())
    doc["ranges"] = {name: asdict(cls.range) for name, cls in classes.items()}
    doc["mode"] = mode
    cls = next(iter(classes.values()))
    doc["min_area_px"], doc["max_area_px"] = cls.min_area_px, cls.max_area_px
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return str(path)


def job_hash(job: Job) -> str:
    """A hash of the input file (size, and its first and last megabyte), the options and the version of
    mocap2anim (a take tracked by another version is tracked again)."""
    from . import __version__

    h = hashlib.sha256()
    h.update(json.dumps({"track": job.track, "exports": job.exports, "version": __version__}, sort_keys=True,
                        default=str).encode())
    p = Path(job.input)
    if p.is_file():
        size = p.stat().st_size
        h.update(str(size).encode())
        with open(p, "rb") as f:
            h.update(f.read(1 << 20))
            if size > 2 << 20:
                f.seek(-(1 << 20), os.SEEK_END)
                h.update(f.read())
    return h.hexdigest()


def _up_to_date(job: Job, digest: str) -> bool:
    from .take import recorded_options

    take = Path(job.take_path)
    if job.force or not take.is_file():
        return False
    recorded = (recorded_options(take) or {}).get("batch", {}).get("hash")
    return recorded == digest and all(Path(e["output"]).is_file() for e in job.exports)


def run_job(job: Job) -> dict:
    """Track one take and write its exports. Never raises: the result says what happened."""
    from .take import Take, save_take
    from .track import TrackOptions, track

    start = time.perf_counter()
    result: dict[str, Any] = {"name": job.name, "frames": 0, "fps": 0.0, "outputs": [], "error": "",
                              "skipped": False}
    try:
        digest = job_hash(job)
        if _up_to_date(job, digest):
            result.update(skipped=True, outputs=[job.take_path] + [e["output"] for e in job.exports])
            return result
        Path(job.take_path).parent.mkdir(parents=True, exist_ok=True)
        take = track(job.input, TrackOptions.from_mapping(job.track), progress=False, frames=job.frames)
        options = {**take.options, "batch": {"hash": digest, "name": job.name}}
        take = Take(take.source, take.time_s, take.head, take.markers, take.pupils, options, take.created_by)
        save_take(take, job.take_path, force=True)
        result["frames"] = take.frame_count
        result["outputs"].append(job.take_path)
        for ex in job.exports:
            result["outputs"] += [str(p) for p in _export(take, ex, job.take_path)]
    except Mocap2AnimError as exc:
        result["error"] = str(exc)
    except Exception as exc:  # a bug in one take must not stop the batch
        result["error"] = f"internal error: {type(exc).__name__}: {exc}"
    elapsed = time.perf_counter() - start
    result["fps"] = result["frames"] / elapsed if elapsed > 0 else 0.0
    return result


def _export_spec(ex: dict, where: str = "export"):
    from .export.take_export import ExportSpec

    return ExportSpec.from_mapping(ex, where)


def _export(take, ex: dict, take_path: str) -> list:
    """Write one export table of a batch file through the same path as ``mocap2anim export``."""
    from .export.take_export import export_take

    return export_take(take, _export_spec(ex), force=True, take_path=take_path).written


def run_batch(jobs: list[Job], workers: int | None = None, scheduler: str | None = None,
              stream=None) -> list[dict]:
    """Run every job; print a line per finished take and the overall count; return one result per take.

    Chunks of one long take run like any job, anywhere; once all of a take's chunks are in, they are
    stitched (every source frame once) and the take's exports are written here.

    Parameters
    ----------
    workers : int, optional
        Local processes (default: the machine's cores).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask distributed scheduler; the same work goes to its workers,
        and Dask re-runs the takes of a worker that is lost.
    """
    stream = stream or sys.stderr
    groups: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        if job.part_of:
            groups.setdefault(job.part_of, []).append(i)
    todo = list(range(len(jobs)))
    finished: dict[int, dict] = {}
    for name, members in groups.items():          # a whole take that is up to date skips its chunks
        whole = _whole(jobs[members[0]])
        if _up_to_date(whole, job_hash(whole)):
            for i in members:
                todo.remove(i)
            finished[members[0]] = {"name": name, "frames": 0, "fps": 0.0, "skipped": True, "error": "",
                                    "outputs": [whole.take_path] + [e["output"] for e in whole.exports]}
    results: dict[int, dict] = {}
    total = len(todo)

    def report(i: int, r: dict) -> None:
        results[i] = r
        state = "skipped (up to date)" if r["skipped"] else ("FAILED: " + r["error"] if r["error"] else
                                                              f"{r['frames']} frames, {r['fps']:.1f} fps")
        print(f"[{len(results)}/{total}] {r['name']}: {state}", file=stream, flush=True)

    if scheduler:
        _run_on_dask(scheduler, jobs, todo, report)
    elif todo:
        _run_in_processes(workers, jobs, todo, report)
    for name, members in groups.items():
        if members[0] in finished:
            continue
        finished[members[0]] = _stitch(jobs, members, results)
        for i in members:
            results.pop(i, None)
    finished.update(results)
    return [finished[i] for i in sorted(finished)]


def _run_on_dask(scheduler: str, jobs: list[Job], todo: list[int], report) -> None:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = Client(scheduler, timeout="10s")
    except OSError as exc:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler!r} ({exc})") from None
    try:
        futures = {client.submit(run_job, jobs[i], key=f"mocap2anim-{i}-{jobs[i].name}", retries=3,
                                 pure=False): i for i in todo}
        for fut in as_completed(futures):
            report(futures[fut], fut.result())
    finally:
        client.close()


def _run_in_processes(workers: int | None, jobs: list[Job], todo: list[int], report) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = max(1, min(workers or os.cpu_count() or 1, len(todo)))
    # "spawn", not fork: a forked child of a process with threads (bpy, OpenCV, Dask) can deadlock.
    from .threads import share_cores

    with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                             initializer=share_cores, initargs=(n,)) as pool:
        futures = {pool.submit(run_job, jobs[i]): i for i in todo}
        for fut in as_completed(futures):
            report(futures[fut], fut.result())


def _whole(chunk: Job) -> Job:
    assert chunk.final is not None, "a chunk job knows its whole take"
    return chunk.final


def _stitch(jobs: list[Job], members: list[int], results: dict[int, dict]) -> dict:
    from .chunks import stitch_takes
    from .take import Take, load_take, save_take

    whole = _whole(jobs[members[0]])
    out: dict[str, Any] = {"name": whole.name, "frames": 0, "fps": 0.0, "outputs": [], "error": "",
                           "skipped": False}
    errors = [results[i]["error"] for i in members if results.get(i, {}).get("error")]
    if errors:
        out["error"] = errors[0]
        return out
    try:
        parts = [load_take(jobs[i].take_path, mapped=True) for i in members]
        take = stitch_takes(parts, list(jobs[members[0]].chunks))
        options = {**take.options, "batch": {"hash": job_hash(whole), "name": whole.name}}
        take = Take(take.source, take.time_s, take.head, take.markers, take.pupils, options, take.created_by)
        save_take(take, whole.take_path, force=True)
        for i in members:
            Path(jobs[i].take_path).unlink(missing_ok=True)
        layout = jobs[members[0]].track.get("face_markers")
        if layout and Path(layout).name.startswith("."):
            Path(layout).unlink(missing_ok=True)
        out["outputs"].append(whole.take_path)
        for ex in whole.exports:
            out["outputs"] += [str(p) for p in _export(take, ex, whole.take_path)]
        out["frames"] = take.frame_count
        seconds = sum(results[i]["frames"] / results[i]["fps"] for i in members if results[i]["fps"])
        out["fps"] = take.frame_count / seconds if seconds else 0.0
    except Mocap2AnimError as exc:
        out["error"] = str(exc)
    return out


def summary_table(results: list[dict]) -> str:
    """The end-of-batch table: take, frames, fps, outputs, error."""
    rows = [("take", "frames", "fps", "outputs", "error")]
    for r in results:
        rows.append((r["name"], str(r["frames"]) if not r["skipped"] else "-",
                     f"{r['fps']:.1f}" if r["frames"] else "-", str(len(r["outputs"])),
                     "up to date, skipped" if r["skipped"] else (r["error"] or "")))
    widths = [max(len(row[c]) for row in rows) for c in range(4)]
    lines = ["  ".join(row[c].ljust(widths[c]) for c in range(4)) + "  " + row[4] for row in rows]
    failed = sum(bool(r["error"]) for r in results)
    lines.append(f"{len(results)} take(s): {len(results) - failed} ok, {failed} failed")
    return "\n".join(lines)
