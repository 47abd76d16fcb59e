"""The ``mocap2anim`` command line.

One vocabulary across all subcommands (``docs/``, and the project's design notes in
``../shared/DESIGN.md`` beside the repository): options that several subcommands share keep one name
and one meaning. Typed errors become one line on stderr and exit code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import math
import sys
import traceback
import warnings
from fractions import Fraction

from . import __version__
from .atomic import check_output_path
from .errors import InputError, Mocap2AnimError

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _fps(text: str) -> Fraction:
    from .take import parse_fps

    try:
        return parse_fps(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive number")
    return value


def build_parser() -> argparse.ArgumentParser:
    from .frames import DEINTERLACE_MODES
    from .track import HEAD_METHODS, MARKER_MODES

    parser = argparse.ArgumentParser(
        prog="mocap2anim",
        description="Turn one camera's footage of a face into animation on a shape-key rig or a UsdSkel "
                    "character.",
    )
    parser.add_argument("--version", action="version", version=f"mocap2anim {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error")

    t = sub.add_parser("track", parents=[common], help="track a video or images into a take (JSON)",
                       description="Track every decoded frame of INPUT (a video, an image, a folder of "
                                   "images or a glob) and write a take.")
    t.add_argument("input", metavar="INPUT")
    t.add_argument("-o", "--output", required=True, metavar="TAKE.json",
                   help="the take: JSON, or the binary form when it ends in .npz (long takes)")
    t.add_argument("--force", action="store_true", help="replace an existing output")
    t.add_argument("--head", choices=HEAD_METHODS, default="none", help="head-pose tracker (default: none)")
    t.add_argument("--camera", metavar="CAMERA.json", help="camera intrinsics file")
    t.add_argument("--fiducial-dict", default="apriltag_36h11",
                   help="fiducial dictionary (default: apriltag_36h11)")
    t.add_argument("--marker-id", type=int, metavar="N", help="fiducial marker id to follow")
    t.add_argument("--marker-size-m", type=_positive_float, metavar="M", help="fiducial side length, metres")
    t.add_argument("--tag-board", metavar="BOARD.json",
                   help="follow a board of fiducial tags (a head band: `mocap2anim board`), not one tag")
    t.add_argument("--head-rig", type=_two_lengths, default=(0.6, 0.3), metavar="A,B",
                   help="3-marker rig: left-right distance A and front marker offset B, metres (default "
                        "0.6,0.3)")
    t.add_argument("--head-colour", default="orange", metavar="NAME",
                   help="colour of the 3 rig markers, a hint for automatic ranges (default orange)")
    t.add_argument("--head-ranges", metavar="RANGES.json", help="rig marker HSV ranges set by hand")
    t.add_argument("--face-markers", metavar="LAYOUT.json", help="facial marker layout (examples/layouts/)")
    t.add_argument("--face-labels", metavar="LABELS.json",
                   help="manual first-frame labels {FDP: [x, y]}, instead of fitting the layout")
    t.add_argument("--marker-mode", choices=MARKER_MODES, default=None,
                   help="marker segmentation mode (default: the layout's, else colour)")
    t.add_argument("--pupils", action="store_true", help="track pupils, gaze and blinks")
    t.add_argument("--landmarks", action="store_true",
                   help="markerless: a face-landmark model's points as the FDP markers, and the head pose "
                        "and eyes from them unless --head or --pupils name another tracker (needs "
                        "pip install 'mocap2anim[landmarks]')")
    t.add_argument("--overlay", metavar="OUT.mp4", help="write a tracking overlay video")
    t.add_argument("--debug-overlay", metavar="OUT.mp4",
                   help="with --head markers3: a video of the rig search on every frame (candidates, "
                        "search window, the chosen triple and why a frame is lost)")
    t.add_argument("--images-fps", type=_fps, default=Fraction(30), metavar="N",
                   help="frame rate of image sequences (default 30; ratios such as 30000/1001 welcome)")
    t.add_argument("--no-autorotate", dest="autorotate", action="store_false",
                   help="keep the stored pixels; do not turn frames to the file's display rotation")
    t.add_argument("--deinterlace", choices=DEINTERLACE_MODES, default="auto",
                   help="deinterlace: auto (when the stream says it is interlaced), off, bwdif or yadif")
    t.add_argument("--field-rate", action="store_true",
                   help="with deinterlacing, one frame per field with its own timestamp (50i -> 50 fps)")
    t.set_defaults(func=_cmd_track)

    e = sub.add_parser("export", parents=[common], help="export a take as USD or .blend animation")
    e.add_argument("take", metavar="TAKE.json")
    e.add_argument("-o", "--output", required=True, metavar="OUT.usda|.usdc|.usdz|.blend")
    e.add_argument("--fps", type=_fps, default=Fraction(24), help="animation frame rate (default 24)")
    e.add_argument("--rig", metavar="RIG.blend|RIG.usda")
    e.add_argument("--map", default="fap", metavar="fap|arkit|MAP.json",
                   help="shape-key mapping: FAP names (the sample rig), ARKit-52 names, or a JSON/TOML file")
    e.add_argument("--smooth", metavar="HZ[,BETA]",
                   help="zero-phase One-Euro smoothing: cut-off at rest in Hz (e.g. 1.5), optional speed "
                        "coefficient")
    e.add_argument("--head-smoothing", metavar="S", type=_seconds,
                   help="zero-phase smoothing of the keyed head rotation, seconds: the reach of a spline "
                        "that weighs each frame by its measured precision (a fiducial take's), else a "
                        "Gaussian sigma (default 0.05 for --head fiducial takes, else 0; 0 turns it off)")
    e.add_argument("--no-sound", dest="sound", action="store_false",
                   help="leave the source's sound out (default: OUT.wav beside the output, in the .blend's "
                        "sequencer or the USD's SpatialAudio prim, on the keys' clock)")
    e.add_argument("--no-reference", dest="reference", action="store_false",
                   help="leave the reference video out of a .blend (default: OUT.reference.mp4 beside it, "
                        "one picture per key, as a movie strip and behind the camera)")
    e.add_argument("--force", action="store_true", help="replace an existing output")
    e.set_defaults(func=_cmd_export)

    c = sub.add_parser("calibrate", parents=[common], help="calibrate a camera from chessboard photos")
    c.add_argument("images", nargs="+", metavar="IMAGES")
    c.add_argument("--board", required=True, type=_board, metavar="COLSxROWS",
                   help="chessboard: inner corners, e.g. 9x6; ChArUco: squares, e.g. 7x5")
    c.add_argument("--square-m", required=True, type=_positive_float, metavar="S", help="square side, metres")
    c.add_argument("--charuco-dict", metavar="DICT", help="calibrate from a ChArUco board of this dictionary")
    c.add_argument("-o", "--output", required=True, metavar="CAMERA.json")
    c.add_argument("--force", action="store_true", help="replace an existing output")
    c.set_defaults(func=_cmd_calibrate)

    g = sub.add_parser("board", parents=[common], help="make a head band of fiducial tags (file and print)",
                       description="Write a board file for `track --head fiducial --tag-board` describing "
                                   "tags standing on a head band, and a picture of the tags at true size to "
                                   "print.")
    g.add_argument("-o", "--output", required=True, metavar="BOARD.json")
    g.add_argument("--ids", type=_ids, default=(0, 1, 2), metavar="I,J,...",
                   help="the tags' ids, left to right as the camera sees them (default 0,1,2)")
    g.add_argument("--size-m", type=_positive_float, default=0.03, metavar="S",
                   help="side of each tag's black square, metres (default 0.03)")
    g.add_argument("--radius-m", type=_positive_float, default=0.09, metavar="R",
                   help="the band's radius where the tags stand, metres (default 0.09, an adult forehead)")
    g.add_argument("--spacing-deg", type=_positive_float, metavar="DEG",
                   help="angle between neighbouring tags about the head (default: as close as they fit)")
    g.add_argument("--fiducial-dict", default="apriltag_36h11", help="dictionary (default: apriltag_36h11)")
    g.add_argument("--image", metavar="TAGS.png", help="also write the tags at true size to print")
    g.add_argument("--dpi", type=_positive_float, default=300.0,
                   help="the picture's resolution (default 300)")
    g.add_argument("--force", action="store_true", help="replace existing outputs")
    g.set_defaults(func=_cmd_board)

    i = sub.add_parser("info", parents=[common], help="print a readable summary of a take")
    i.add_argument("take", metavar="TAKE.json")
    i.set_defaults(func=_cmd_info)

    p = sub.add_parser("plot", parents=[common], help="plot a take's curves to a PNG")
    p.add_argument("take", metavar="TAKE.json")
    p.add_argument("-o", "--output", required=True, metavar="CURVES.png")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=_cmd_plot)

    d = sub.add_parser("demo", parents=[common], help="run the whole pipeline on the shipped example")
    d.add_argument("-o", "--output", default="mocap2anim-demo", metavar="DIR")
    d.add_argument("--force", action="store_true", help="replace existing outputs in DIR")
    d.add_argument("--markerless", action="store_true",
                   help="the markerless example (examples/markerless: face landmarks only; needs "
                        "pip install 'mocap2anim[landmarks]')")
    d.set_defaults(func=_cmd_demo)

    b = sub.add_parser("batch", parents=[common], help="run many takes from a batch file")
    b.add_argument("batch", metavar="BATCH.toml")
    b.add_argument("--jobs", type=int, metavar="N",
                   help="local worker processes (default: the machine's cores)")
    b.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing Dask distributed cluster")
    b.add_argument("--force", action="store_true", help="re-run takes that are up to date")
    b.set_defaults(func=_cmd_batch)
    return parser


def _cmd_track(args) -> int:
    from .take import save_take
    from .track import TrackOptions, track

    options = TrackOptions(
        head=args.head, camera=args.camera, fiducial_dict=args.fiducial_dict, marker_id=args.marker_id,
        marker_size_m=args.marker_size_m, tag_board=args.tag_board, face_markers=args.face_markers,
        marker_mode=args.marker_mode,
        pupils=args.pupils, landmarks=args.landmarks, images_fps=args.images_fps, head_rig_m=args.head_rig,
        head_colour=args.head_colour,
        head_ranges=args.head_ranges, face_labels=args.face_labels, autorotate=args.autorotate,
        deinterlace=args.deinterlace, field_rate=args.field_rate,
    )
    options.check()
    check_output_path(args.output, args.force)  # fail before decoding a long video
    if args.overlay:
        check_output_path(args.overlay, args.force)
    if args.debug_overlay:
        if options.head not in ("markers3", "markers3-approx"):
            raise InputError("--debug-overlay shows the head rig's search: it needs --head markers3 or "
                             "markers3-approx")
        check_output_path(args.debug_overlay, args.force)
    take = track(args.input, options)
    save_take(take, args.output, force=args.force)
    if args.debug_overlay:
        from .overlay import write_rig_debug_overlay

        write_rig_debug_overlay(args.input, options, args.debug_overlay, force=args.force)
        print(f"wrote {args.debug_overlay}")
    if args.overlay:
        from .camera import load_camera
        from .overlay import write_overlay

        write_overlay(take, args.input, args.overlay, load_camera(args.camera) if args.camera else None,
                      force=args.force)
        print(f"wrote {args.overlay}")
    print(f"wrote {args.output}: {take.frame_count} frames, {take.duration_s:.3f} s; "
          f"timing: {take.source.timing.summary()}")
    return EXIT_OK


def _seconds(text: str) -> float:
    """A non-negative number of seconds, for argparse (one clear error line otherwise)."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not value >= 0 or value != value:
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds >= 0")
    return value


def _cmd_export(args) -> int:
    from .export.take_export import ExportSpec, export_take
    from .take import load_take

    spec = ExportSpec(output=args.output, fps=args.fps, mapping=args.map, rig=args.rig, smooth=args.smooth,
                      head_smoothing_s=args.head_smoothing, sound=args.sound, reference=args.reference)
    take = load_take(args.take)
    print(export_take(take, spec, force=args.force, take_path=args.take).summary())
    return EXIT_OK


def _two_lengths(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not A,B (two lengths in metres, e.g. 0.6,0.3)") \
            from None
    if not (a > 0 and b > 0):
        raise argparse.ArgumentTypeError(f"{text!r}: both lengths must be positive")
    return a, b


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not COLSxROWS, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"{text!r}: a board needs at least 2x2")
    return cols, rows


def _cmd_calibrate(args) -> int:
    from .camera import calibrate_chessboard, save_camera

    check_output_path(args.output, args.force)
    result = calibrate_chessboard(args.images, args.board, args.square_m, args.charuco_dict)
    save_camera(result.camera, args.output, force=args.force, rms_px=result.rms_px)
    cam = result.camera
    print(f"wrote {args.output}: fx {cam.fx:.1f} fy {cam.fy:.1f} cx {cam.cx:.1f} cy {cam.cy:.1f} px; "
          f"RMS reprojection error {result.rms_px:.3f} px from {len(result.used)} of "
          f"{len(result.used) + len(result.rejected)} images")
    for path in result.rejected:
        print(f"  board not found in {path}")
    return EXIT_OK


def _ids(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a list of tag ids such as 0,1,2") from None
    if any(i < 0 for i in ids):
        raise argparse.ArgumentTypeError(f"{text!r}: tag ids are 0 or more")
    return ids


def _cmd_board(args) -> int:
    from .head.tag_board import TagBoard, band_spacing_deg, save_board, write_strip_image

    check_output_path(args.output, args.force)
    if args.image:
        check_output_path(args.image, args.force)
    spacing = band_spacing_deg(args.size_m, args.radius_m, args.fiducial_dict, args.spacing_deg)
    board = TagBoard.head_band(args.ids, args.size_m, args.radius_m, spacing, args.fiducial_dict)
    if args.image:
        write_strip_image(board, args.image, args.dpi, force=args.force)
    save_board(board, args.output, force=args.force)
    arc_mm = args.radius_m * math.radians(spacing) * 1000
    print(f"wrote {args.output}: tags {','.join(map(str, board.ids))} ({args.fiducial_dict}), "
          f"{args.size_m * 1000:g} mm, {spacing:.1f} deg apart on a {args.radius_m * 1000:g} mm band: glue "
          f"each on stiff card, the middle of the set facing forward, centres {arc_mm:.1f} mm apart along "
          f"the band")
    if args.image:
        print(f"wrote {args.image} at {args.dpi:g} dpi (print at 100 %)")
    return EXIT_OK


def _cmd_batch(args) -> int:
    from .batch import load_batch, run_batch, summary_table

    jobs = load_batch(args.batch, force=args.force)
    results = run_batch(jobs, workers=args.jobs, scheduler=args.scheduler)
    print(summary_table(results))
    return EXIT_INTERNAL if any(r["error"] for r in results) else EXIT_OK


def _cmd_demo(args) -> int:
    from .demo import run_demo

    result = run_demo(args.output, force=args.force, example="markerless" if args.markerless else "demo")
    print((result.folder / "summary.txt").read_text().rstrip())
    print("outputs: " + ", ".join(str(p) for p in result.written))
    return EXIT_OK


def _cmd_plot(args) -> int:
    from .plot import plot_take
    from .take import load_take

    check_output_path(args.output, args.force)
    print(f"wrote {plot_take(load_take(args.take), args.output, force=args.force)}")
    return EXIT_OK


def _cmd_info(args) -> int:
    from .take import describe_take, load_take

    print(describe_take(load_take(args.take), name=args.take))
    return EXIT_OK


def _show_warning(message, category, filename, lineno, file=None, line=None):
    from .media import MediaNote
    from .track import TrackerInfo

    kind = "note" if issubclass(category, (TrackerInfo, MediaNote)) else "warning"
    message = str(message).splitlines()[0] if str(message) else message
    print(f"mocap2anim: {kind}: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    with warnings.catch_warnings():
        warnings.simplefilter("always")          # every run says what it assumed
        warnings.showwarning = _show_warning
        return _run(args, debug)


def _run(args, debug: bool) -> int:
    try:
        return args.func(args)
    except Mocap2AnimError as exc:
        if debug:
            traceback.print_exc()
        print(f"mocap2anim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("mocap2anim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug: still one line unless --debug
        if debug:
            traceback.print_exc()
        else:
            print(f"mocap2anim: internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                  f"traceback)",
                  file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    raise SystemExit(main())
