"""The ``mocap2usd`` command line: parses arguments, calls the API, reports.

Exit codes: 0 success, 1 bad input or a failed result (file:line errors, validation
errors), 2 unusable arguments (argparse's own convention).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ._version import __version__
from .errors import ConversionError, ParseError, UsageError

from .options import (CURVES, DEFAULT_FPS, FORMATS, GAP_POLICIES, IN_PLACE_MODES, JOINT_ORIENTS,
                      MISSING_POLICIES, MODES, PURPOSES, ROTATION_ORDERS, UNITS, UP_AXES,
                      VIEWS, ConvertOptions)

__all__ = ["main", "build_parser", "FLAGS"]

EXIT_OK, EXIT_INPUT, EXIT_USAGE = 0, 1, 2
#: Library parameter -> the flag that sets it, where the two are not simply related
#: (``<<name=value>>`` entries for flags that stand for one value).
FLAGS = {"keys": "--key", "holds": "--hold", "keep_ends=False": "--no-keep-ends",
         "proxy=False": "--no-proxy", "allow_single_frame=True": "--allow-single-frame",
         "fmt": "--format", "trim": "--range", "input_dir": "INPUT_DIR",
         "loop=auto": "--loop auto", "allow_stale=True": "--allow-stale", "joint_map": "--map",
         "allow_long=True": "--allow-long"}
_DEFAULTS = ConvertOptions()


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"'{text}' must be a positive number")
    return v


def _whole(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a frame number") from None
    if not (v == v and abs(v) < 2**52 and v.is_integer()):
        raise argparse.ArgumentTypeError(f"'{text}' must be a whole frame number")
    return v


def _add_convert_options(p):
    """Options shared by convert and batch (defaults from ConvertOptions)."""
    p.add_argument("--fps", type=_positive_float, default=None,
                   help=f"capture rate (default: {DEFAULT_FPS:g} for AMC, the CMU rate, since "
                        f"AMC files state none; a BVH's own Frame Time, snapped to the common "
                        f"rate it rounds: 0.0333333 is 30; an FBX's own GlobalSettings rate); "
                        f"without --rate it is also the "
                        f"take's timeCodesPerSecond and framesPerSecond")
    p.add_argument("--rate", type=_positive_float, default=None, metavar="R",
                   help="resample to R frames per second, one sample per output frame "
                        "(rotations slerped the short way, translations and extents "
                        "linearly; exact where an output instant meets a captured frame); "
                        "timeCodesPerSecond = framesPerSecond = R. The first captured "
                        "instant is kept; when the last falls between output frames the "
                        "take runs on to the next frame, which holds the last pose (default: "
                        "the capture rate, no resampling)")
    p.add_argument("--start-frame", type=_whole, default=None, metavar="N",
                   help="time code of the take's first frame, e.g. 1001 (default: the "
                        "source's own first frame number: the AMC's, 1 for a BVH, FBX time "
                        "× rate for an FBX, where time 0 is frame 0); retime keys, ranges "
                        "and inspect then speak in these time codes")
    p.add_argument("--up-axis", choices=list(UP_AXES), default=_DEFAULTS.up_axis,
                   help="stage up axis; Z turns the whole take (rest, bind, animation, "
                        "extents) +90 degrees about X so the figure stands along +Z, for "
                        "Z-up stages (Blender, Houdini set to Z-up, Omniverse) (default Y)")
    p.add_argument("--ground", action="store_true",
                   help="lift or lower the take so its lowest joint over the whole take "
                        "touches height 0")
    p.add_argument("--origin", action="store_true",
                   help="move the take so its root starts at the origin of the ground plane")
    p.add_argument("--units", choices=list(UNITS), default=_DEFAULTS.units,
                   help="output length unit; metersPerUnit is written to match "
                        "(default cm; 'source' keeps the ASF unit)")
    p.add_argument("--meters-per-unit", type=_positive_float, default=None, metavar="M",
                   help="metres per source length unit, overriding ':units length' "
                        "(default: 0.0254 / length, the CMU/Vicon meaning: 0.45 gives "
                        "0.0564444; BVH, which has no unit: 0.01, centimetres)")
    p.add_argument("--no-proxy", dest="proxy", action="store_false",
                   help="leave out the figure mesh (the bone-shaped proxy, or an FBX's own "
                        "skinned mesh; usdview then shows only the guide bones)")
    p.add_argument("--proxy-purpose", choices=list(PURPOSES), default=_DEFAULTS.proxy_purpose,
                   help="purpose of the figure mesh: default (shown by every consumer, "
                        "Blender's importer included), proxy (viewers only, hidden from "
                        "renders; Blender skips it unless told to import proxies), render or "
                        "guide (default: default)")
    p.add_argument("--joint-orient", choices=list(JOINT_ORIENTS),
                   default=_DEFAULTS.joint_orient,
                   help="joint frames: bone (+Y along each bone towards its end, twist "
                        "closest to the ASF axes; Blender draws bones along +Y) or asf (the "
                        "ASF axis frames, local rotations are the raw dofs); joint positions "
                        "are the same either way (default: bone)")
    p.add_argument("--missing", choices=list(MISSING_POLICIES), default=_DEFAULTS.missing,
                   help="a bone absent from a frame: error (default), hold the previous "
                        "frame's value, or rest (zero)")
    p.add_argument("--gaps", choices=list(GAP_POLICIES), default=_DEFAULTS.gaps,
                   help="frame numbers that skip (101 after 99): error (default), hold the "
                        "frame before the gap, or interpolate the dof values linearly; a "
                        "warning names the gap. Repeated or decreasing numbers are always an "
                        "error")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")


def _add_layer_arguments(p, kind: str, record: str):
    """TAKE, -o and --refresh: what every command writing a layer over a take takes."""
    p.add_argument("take", nargs="?", default=None,
                   help="a take, or any layer whose stage holds one (retime and edit layers "
                        "stack)")
    p.add_argument("-o", "--output", default=None,
                   help="the new layer (.usda/.usdc/.usd); required unless --refresh")
    p.add_argument("--refresh", default=None, metavar="LAYER",
                   help=f"remake the {kind} layer LAYER from its own record {record} over "
                        f"its source as it is now, in place and atomically; takes no other "
                        f"option")


class _Parser(argparse.ArgumentParser):
    """argparse with errors people can act on: one line naming the command (no usage
    block), the nearest option or choice to a typo, the ``--flag=-value`` form for a value
    that starts with '-', and where to read the options."""

    def add_argument(self, *args, **kwargs):
        # choices read in any case where that is unambiguous (--up-axis z, --mode BAKE)
        choices = kwargs.get("choices")
        if choices and "type" not in kwargs and all(isinstance(c, str) for c in choices):
            if all(c == c.lower() for c in choices):
                kwargs["type"] = str.lower
            elif all(c == c.upper() for c in choices):
                kwargs["type"] = str.upper
        return super().add_argument(*args, **kwargs)

    def error(self, message):
        import difflib
        import re
        hint = ""
        m = re.match(r"argument (\S+?)(?:/\S+)?: invalid choice: '([^']*)' \(choose from "
                     r"(.*)\)$", message)
        if m:
            choices = [c.strip(" '") for c in m.group(3).split(",")]
            near = difflib.get_close_matches(m.group(2), choices, n=1, cutoff=0.5)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
        m = re.match(r"argument (\S+?)(?:/\S+)?: expected one argument$", message)
        if m:
            hint = (f" (a value that starts with '-' is written {m.group(1)}=VALUE, "
                    f"e.g. {m.group(1)}=-5:0)")
        m = re.match(r"unrecognized arguments: (\S+)", message)
        if m:
            given = m.group(1).split("=")[0]
            options = [o for a in self._actions for o in a.option_strings]
            near = difflib.get_close_matches(given, options, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]}?)" if near else ""
        self.exit(2, f"{self.prog}: error: {message}{hint}\n"
                     f"('{self.prog} --help' lists the options)\n")


def _add_allow(p, stale: bool = False, long: bool = False):
    """--allow-stale and --allow-long, for the commands they apply to."""
    if stale:
        p.add_argument("--allow-stale", action="store_true",
                       help="go on over a stale layer (one whose source changed since it "
                            "was made: what validate calls an error), with a warning, instead "
                            "of refusing; the fix is the layer's --refresh")
    if long:
        p.add_argument("--allow-long", action="store_true",
                       help="allow a result longer than its source and than 200,000 frames "
                            "(refused by default: it takes minutes and gigabytes)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mocap2usd",
        description="Convert Acclaim motion capture (ASF skeleton + AMC motion) to OpenUSD "
                    "UsdSkel takes, and retime takes as new layers over the original.")
    parser.add_argument("--version", action="version", version=f"mocap2usd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("convert", help="ASF + AMC, BVH or FBX -> one UsdSkel take",
                       description="Read an ASF/AMC pair (or a BVH or FBX file), run forward "
                                   "kinematics and write a "
                                   "UsdSkel take (SkelRoot, Skeleton, SkelAnimation, figure "
                                   "mesh). The output format follows the extension: .usda, "
                                   ".usdc, .usd (crate) or .usdz. The file appears only once "
                                   "written and validated.")
    p.add_argument("asf", metavar="SOURCE",
                   help="skeleton (.asf), or a .bvh or .fbx file (skeleton and motion in "
                        "one; binary or ASCII FBX 6.1-7.7: its LimbNode skeleton, sampled "
                        "at the file's frame rate over the animation stack's span, or an FBX 6 "
                        "take's)")
    p.add_argument("amc", metavar="MOTION", nargs="?", default=None,
                   help="motion (.amc) for an .asf skeleton; none for a .bvh or .fbx")
    p.add_argument("-o", "--output", required=True, help="output take (.usda/.usdc/.usd/.usdz)")
    p.add_argument("--name", default=None,
                   help="name of the take's root prim (the defaultPrim; its Skeleton, "
                        "Animation and Figure prims are named after it): a valid USD prim "
                        "name (letters, digits, _; not starting with a digit) (default: the "
                        "AMC file name, made valid)")
    p.add_argument("--take", default=None, metavar="STACK",
                   help="the FBX animation stack (an FBX 6 file's take) to convert, by "
                        "name ('mocap2usd inspect FILE.fbx' lists them) (default: the "
                        "file's first)")
    _add_convert_options(p)
    p.add_argument("--no-validate", dest="validate", action="store_false",
                   help="skip validation of the written file before it is put in place")
    _add_allow(p, long=True)
    _add_progress(p)
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("validate", help="check a take with UsdValidation and our validators",
                       description="Run pxr.UsdValidation's validators and mocap2usd's own "
                                   "(joint order and paths, array lengths at every sample, "
                                   "unit and sign-continuous quaternions, bind = rest "
                                   "composed, stage metadata). Exit 1 on any error.")
    p.add_argument("file", help="a USD file (any layer whose stage holds a take)")
    p.add_argument("--ours-only", action="store_true",
                   help="run only the mocap2usd validators")
    p.add_argument("--json", action="store_true", help="print findings as JSON")
    _add_progress(p, summary=False)
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("retime", help="warp a take's timing into a new layer over it",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write a new layer that sublayers TAKE (by a relative "
                                   "path) and plays it with new timing. TAKE is never "
                                   "modified.",
                       epilog="example (the ball catch of punch_kick at frame 150 moves to "
                              "160,\nfirst and last frames pinned):\n"
                              "  mocap2usd retime punch_kick.usdc -o punch_kick.late.usda "
                              "--key 150:160\n"
                              "a negative frame needs the = form: --key=-10:0\n\n"
                              "how the options combine: --range trims the source first; then\n"
                              "--key (with --keep-ends) or --reverse set the map; --hold\n"
                              "inserts frozen spans (later frames shift); --speed scales and\n"
                              "--offset shifts the output. --key is refused with --speed,\n"
                              "--offset or --reverse (they would move the keys); --rate stands\n"
                              "alone. Frames are the take's time codes. A retime that changes\n"
                              "nothing, or leaves fewer than 2 frames, is refused.\n\n"
                              "remake a layer over a source that changed since:\n"
                              "  mocap2usd retime --refresh punch_kick.late.usda")
    _add_layer_arguments(p, "retime", "(source, keys, curve, mode, options)")
    p.add_argument("--key", action="append", default=[], metavar="SRC:DST", type=_key,
                   help="the pose at source frame SRC plays at output frame DST; repeat for "
                        "more keys, increasing in both")
    p.add_argument("--hold", action="append", default=[], metavar="FRAME:COUNT", type=_hold,
                   help="freeze the pose at source frame FRAME for COUNT output frames where "
                        "the take reaches it; later frames shift by COUNT (repeatable)")
    p.add_argument("--reverse", action="store_true",
                   help="play the (trimmed) take backwards; keys whose source frames "
                        "decrease play just that span backwards")
    p.add_argument("--allow-single-frame", action="store_true",
                   help="accept a map that leaves fewer than 2 output frames")
    p.add_argument("--keep-ends", action=argparse.BooleanOptionalAction, default=True,
                   help="with --key, keep the first and last frames where they are so the "
                        "clip keeps its length (default: keep)")
    p.add_argument("--speed", type=_positive_float, default=None, metavar="F",
                   help="play F times as fast (2 = twice as fast, 0.5 = half speed)")
    p.add_argument("--offset", type=float, default=None, metavar="N",
                   help="shift the output by N frames")
    p.add_argument("--range", type=_range, default=None, metavar="A:B",
                   help="trim the source to frames A..B first")
    p.add_argument("--rate", type=_positive_float, default=None, metavar="R",
                   help="resample to R frames per second: the same instants, one sample "
                        "per output frame, timeCodesPerSecond = framesPerSecond = R, the "
                        "first frame keeps its time code (as convert --rate). On its own: "
                        "retime the result again for keys or speed. With --mode offset USD's "
                        "own time scaling does it (exact in USD, not in held readers)")
    p.add_argument("--curve", choices=list(CURVES), default=CURVES[0],
                   help="time map between keys: linear (piecewise, speed jumps at keys) or "
                        "smooth (monotone C1 cubic, PCHIP); both hit every key (default "
                        "linear)")
    p.add_argument("--mode", choices=list(MODES), default=MODES[0],
                   help="bake: resampled over opinions at every output frame (default); "
                        "clips: value clips pointing at the source (linear maps only); "
                        "offset: a sublayer LayerOffset (pure --speed/--offset)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    _add_allow(p, stale=True, long=True)
    _add_progress(p)
    p.set_defaults(func=cmd_retime)

    p = sub.add_parser("edit", help="loop, mirror, find foot contacts or put a take in place, "
                                    "as a new layer over it",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write a new layer that sublayers TAKE (by a relative "
                                   "path) and holds the edited take, baked at every frame. "
                                   "TAKE (any take, retime or edit layer) is never modified.",
                       epilog="the operations apply in this order, whichever are given:\n"
                              "  1. --loop (and --cycles) picks and repeats the cycle\n"
                              "  2. --mirror reflects it and swaps left and right\n"
                              "  3. --plant holds the feet where they lie flat, on the "
                              "floor (--floor)\n"
                              "  4. --contacts finds foot contacts on the world motion\n"
                              "  5. --in-place removes the root's travel (--root-motion "
                              "keeps it)\n\n"
                              "examples:\n"
                              "  mocap2usd edit walk.usdc -o walk.cycle.usda --loop auto "
                              "--cycles 3\n"
                              "  mocap2usd edit catch.usdc -o catch.left.usda --mirror\n"
                              "  mocap2usd edit walk.usdc -o walk.inplace.usda --in-place "
                              "xz+yaw --root-motion --contacts\n\n"
                              "the root motion is on /<Take>/<Take>_RootMotion (xformOp:"
                              "translate,\nxformOp:rotateY or rotateZ), in the skeleton's "
                              "space, or with --root-motion root\non the take root's own "
                              "xformOps (xformOp:translate:mocap2usd_root_motion,\n"
                              "xformOp:rotateY:mocap2usd_root_motion, after its own); "
                              "contacts are the\nbool attributes "
                              "mocap2usd:contact:left and :right on the Skeleton.\n\n"
                              "remake a layer over a source that changed since:\n"
                              "  mocap2usd edit --refresh walk.cycle.usda")
    _add_layer_arguments(p, "edit", "(its steps and their options; an auto loop searches "
                                    "again)")
    p.add_argument("--in-place", nargs="?", const="xz", default=None,
                   choices=list(IN_PLACE_MODES),
                   help="remove the root's travel over the ground plane (xz, the default "
                        "when the flag is given alone; the ground plane whatever the up "
                        "axis), or with xz+yaw also its heading about the up axis, smoothed "
                        "(the figure then faces its rest direction); joints relative to the "
                        "root are untouched")
    p.add_argument("--root-motion", nargs="?", const="prim", default=None,
                   choices=["prim", "root"],
                   help="with --in-place, write the removed motion as a time-sampled "
                        "transform: prim (the default when the flag is given alone) on "
                        "/<Take>/<Take>_RootMotion, which composed with the in-place take "
                        "gives the original world motion; root on the take root's own "
                        "xformOps, after its own, so every consumer plays the original "
                        "motion with the skeleton's animation in place (as game engines "
                        "take root motion)")
    p.add_argument("--yaw-smooth", type=float, default=None, metavar="S",
                   help="with --in-place xz+yaw: sigma of the Gaussian that smooths the "
                        "heading, in seconds, so the hips keep their sway (default 0.5; 0: "
                        "remove the heading exactly)")
    p.add_argument("--mirror", action="store_true",
                   help="reflect the take across the skeleton's sagittal plane (through the "
                        "origin, normal to its left-right axis at rest) and swap left and "
                        "right joints: l/r prefixes (CMU/Acclaim), Left/Right, .L/.R, _L/_R "
                        "pair by name")
    p.add_argument("--mirror-map", default=None, metavar="FILE",
                   help="a JSON file whose \"pairs\" object maps left joints to right ones "
                        "(joints it leaves out are central), for skeletons named otherwise")
    p.add_argument("--mirror-axis", choices=["auto", "x", "y", "z"], default="auto",
                   help="the skeleton-space axis to reflect (default auto: from the paired "
                        "joints at rest, snapped to the nearest axis)")
    p.add_argument("--loop", type=_loop, default=None, metavar="A:B|auto",
                   help="make frames A..B a seamless cycle of B-A+1 frames, each pose once: "
                        "frame B+1 (not written) would be frame A again, so a consumer "
                        "playing it cyclically shows no repeated pose; the last --blend "
                        "frames blend towards the pose the take had one cycle earlier, the "
                        "root's travel per cycle is kept. auto picks, of the windows of "
                        "0.5-4 s whose ends are closest in joint rotations, angular "
                        "velocities (x 0.1 s) and root height, the best whose seam turns no "
                        "harder than its cycle, and says which (and when none does)")
    p.add_argument("--blend", type=int, default=None, metavar="N",
                   help="frames the loop's seam is blended over (default 0.2 s, at most half "
                        "the cycle)")
    p.add_argument("--cycles", type=int, default=1, metavar="K",
                   help="with --loop, play the cycle K times, the root advancing by the "
                        "cycle's travel each time (default 1)")
    p.add_argument("--contacts", action="store_true",
                   help="find foot contacts and write them as per-foot bool time samples on "
                        "the Skeleton: a foot touches where one of its joints is within "
                        "1.5%% of the figure's height of its ground (the lowest it gets within "
                        "1 s) and slower than 15%% of the height per second; inspect lists "
                        "them, preview marks them")
    p.add_argument("--plant", action="store_true",
                   help="clean the capture's foot skate: wherever a foot lies flat (heel and "
                        "toe down), hold its ankle put with a two-bone IK on the leg, eased "
                        "in and out over 0.1 s, the knee in its plane and never fully "
                        "straight, the foot keeping its turn; the root comes down smoothly "
                        "where a leg cannot reach; each held foot's sole stands on the "
                        "floor (--floor) and no foot goes through it")
    p.add_argument("--floor", default=None, metavar="auto|none|HEIGHT",
                   help="with --plant: the floor's height on the up axis, in the take's "
                        "units; auto (the default) finds it as the median height of the "
                        "feet's lowest joints where they lie flat. The figure follows the "
                        "contacts' own ground (a captured floor drifts) onto it, each held "
                        "foot's lowest joint stands on it (its median over the contact), "
                        "and at every frame a foot more than 1 mm below it is lifted by "
                        "its leg, the lift eased on and off over 0.03 s (a flat foot never "
                        "floated, a touching one 5 mm at most); none holds the ankles at the "
                        "height they have, with no floor")
    p.add_argument("--feet", type=_two_names, default=None, metavar="LEFT,RIGHT",
                   help="the two foot (ankle) joints; their joints below count too (default: "
                        "the joints named *foot* or *ankle* on each side)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    _add_allow(p, stale=True, long=True)
    _add_progress(p)
    p.set_defaults(func=cmd_edit)

    p = sub.add_parser("retarget", help="put a take on a studio character's skeleton, as a "
                                        "layer over the character asset",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write a new layer that sublayers the character asset (by "
                                   "a relative path) and binds a new SkelAnimation, baked at "
                                   "every frame of TAKE, to the character's Skeleton. Neither "
                                   "TAKE nor the asset is modified.",
                       epilog="example (a CMU walk on Blender's Rigify human metarig):\n"
                              "  mocap2usd retarget walk.usdc -o walk.rigify.usdc --to "
                              "rigify --map cmu-rigify\n\n"
                              "the method: each mapped joint turns so its bone points where "
                              "the source's bone\npoints (whatever the rest poses) and twists "
                              "as the source's twists; hands and head\nturn from the "
                              "character's rest as the source's from theirs (--rest-hands); "
                              "positions\nfollow the character's "
                              "proportions; the hips follow the source root's path\nscaled by "
                              "the ratio of leg lengths; units and up axis become the "
                              "character's.\nfeet stand flat where the source's stand "
                              "(--flat-feet) and stay planted while\nthey lie flat, a two-bone "
                              "IK on each leg (--plant).\n\n"
                              "a map is JSON: {\"joints\": {\"lfemur\": \"thigh_L\", ...}} "
                              "(source joint -> character\njoint; other keys are notes); "
                              "shipped maps: cmu-rigify, mixamo-rigify, cmu-mixamo; --map auto finds\none from the joint names (and --write-map FILE keeps it).\n\n"
                              "remake a layer whose take, character or map changed:\n"
                              "  mocap2usd retarget --refresh hero.walk.usda")
    _add_layer_arguments(p, "retarget", "(take, character, map and skeleton)")
    p.add_argument("--to", default=None, metavar="CHARACTER",
                   help="the character asset (.usd/.usda/.usdc/.usdz) holding a SkelRoot and "
                        "its Skeleton, or the name of a shipped character (rigify: Blender's "
                        "Rigify human metarig, written beside the output as rigify.usdc for "
                        "the layer to sublayer); required unless --refresh")
    p.add_argument("--skeleton", default=None, metavar="PATH",
                   help="the character's Skeleton prim, when the asset holds several")
    p.add_argument("--flat-feet", action=argparse.BooleanOptionalAction, default=True,
                   help="feet and toes take the source's turn from its own stance, so where "
                        "the source's foot stands flat the character's does (as at its "
                        "rest, which rigs build standing on flat feet); --no-flat-feet "
                        "makes them point along the source's foot bones like every other "
                        "joint (default: flat feet)")
    p.add_argument("--rest-hands", action=argparse.BooleanOptionalAction, default=True,
                   help="hands and head turn from the character's own rest as the "
                        "source's wrists and head turn from theirs, relative to the bones "
                        "they hang from, so a relaxed source hand gives the character's "
                        "relaxed hand; --no-rest-hands makes them point along the source's "
                        "bones like every other joint (default: rest hands)")
    p.add_argument("--map", default=None, metavar="MAP",
                   help="the joint map: a JSON file, the name of a shipped map (cmu-rigify, "
                        "mixamo-rigify, cmu-mixamo), or auto: pair the joints by their "
                        "names in each skeleton's convention (Acclaim, Mixamo/HumanIK, "
                        "Rigify, Unreal, SMPL, BVH), checked against both hierarchies, "
                        "and print the pairs; required unless --refresh")
    p.add_argument("--plant", action=argparse.BooleanOptionalAction, default=None,
                   help="keep each character foot put through every stretch the "
                        "source's foot lies flat (found as edit --contacts finds them), with "
                        "a two-bone IK on the leg that blends in and out over 0.1 s, keeps "
                        "the knee in the leg's plane and never straightens it fully; with "
                        "--flat-feet the foot and toes stand flat there, at the ankle's rest "
                        "height; and at every frame lift a foot whose ankle, toes or mesh "
                        "would go more than 1 mm through the floor, eased on and off over "
                        "0.03 s (a flat foot never floated, a touching one 5 mm at most) "
                        "(default: on; "
                        "--no-plant: the legs follow the source's directions only)")
    p.add_argument("--write-map", default=None, metavar="FILE",
                   help="also write the map used (auto or given) to FILE as JSON, to fix "
                        "and reuse with --map FILE")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    _add_allow(p, stale=True)
    _add_progress(p)
    p.set_defaults(func=cmd_retarget)

    p = sub.add_parser("batch", help="convert every AMC, BVH and FBX take below a folder",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Convert every .amc, .bvh and .fbx below INPUT_DIR into "
                                   "OUTPUT_DIR, "
                                   "mirroring the tree, in parallel. Takes whose output "
                                   "records the same source sha256 and options are skipped; "
                                   "a bad take is reported and does not stop the others. "
                                   "Writes OUTPUT_DIR/report.json and report.md.",
                       epilog="pairing, first rule that applies:\n"
                              "  1. the ASF of the same stem (walk.amc -> walk.asf)\n"
                              "  2. Vicon naming: Forrest.Jumping.amc -> Forrest.asf\n"
                              "  3. CMU naming: 07_05-walk.amc -> 07.asf or 07-walk.asf\n"
                              "  4. the only ASF in the AMC's folder\n"
                              "  5. --asf PATH\n"
                              "(.bvh and .fbx files need no pairing; extensions in any "
                              "case)\n"
                              "a takes.toml in INPUT_DIR gives folders and takes their own "
                              "options:\n"
                              "  [\"vicon\"]                      # every take below it\n"
                              "  fps = 100\n"
                              "  meters-per-unit = 0.001\n"
                              "  [\"vicon/Forrest.Jumping.amc\"]  # one take\n"
                              "  start-frame = 1001\n"
                              "  name = \"forrest_jump\"\n"
                              "a take none of these pairs is reported as unpaired.\n"
                              "exit 1 if any take failed or stayed unpaired.")
    p.add_argument("input_dir",
                   help="folder searched recursively for .amc, .bvh and .fbx files")
    p.add_argument("-o", "--output", required=True, help="output folder (created if needed)")
    p.add_argument("--asf", default=None, metavar="PATH",
                   help="skeleton for takes that no other rule pairs")
    p.add_argument("--format", choices=[e.lstrip(".") for e in FORMATS], default="usdc",
                   help="output format (default usdc)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: all local cores)")
    p.add_argument("--dask-scheduler", default=None, metavar="ADDRESS",
                   help="send the work to this Dask scheduler (tcp://host:8786) instead of "
                        "local processes; inputs and outputs must be on shared storage "
                        "(needs mocap2usd[dask])")
    p.add_argument("--dry-run", action="store_true",
                   help="list the pairs and outputs, convert nothing")
    p.add_argument("--index", default=None, metavar="LIBRARY.usda",
                   help="also write a layer with a 'take' variant set on /Library, one "
                        "variant referencing each converted take")
    settings = p.add_mutually_exclusive_group()
    settings.add_argument("--settings", default=None, metavar="TAKES.toml",
                          help="per-folder and per-take options (fps, rate, start-frame, "
                               "up-axis, units, meters-per-unit, name, ...) over this "
                               "command's (default: INPUT_DIR/takes.toml when there is one)")
    settings.add_argument("--no-settings", action="store_true",
                          help="ignore INPUT_DIR/takes.toml")
    p.add_argument("--update", action="store_true",
                   help="replace outputs whose options (or name) changed since they were "
                        "converted; without it such a rerun is refused, naming the outputs "
                        "and the layers over them that would go stale")
    _add_convert_options(p)
    _add_progress(p)
    p.set_defaults(func=cmd_batch)

    p = sub.add_parser("export", help="write what a composed take plays as BVH, AMC or FBX",
                       description="Evaluate TAKE (a take, or any retime, edit or "
                                   "retarget layer or shot over one) at every whole frame and "
                                   "write it as BVH, Y-up (the bind pose as the rest pose "
                                   "with world-aligned joint frames, the root's and any "
                                   "moving joint's position channels, rotation channels in "
                                   "--order, Frame Time from the stage rate); as FBX (binary "
                                   "7400, or --fbx-ascii: LimbNode joints with the take's "
                                   "names, one animation stack of linear keys a frame at "
                                   "the stage rate, the stage's up axis and unit, and with "
                                   "--mesh the skinned figure); or, for a take converted "
                                   "from Acclaim, as AMC for its ASF (--asf).")
    p.add_argument("take", help="a take, or any retime, edit or retarget layer or "
                                 "shot over one")
    p.add_argument("-o", "--output", required=True,
                   help="the file to write: .bvh, .fbx, or .amc for a take converted "
                        "from Acclaim (with --asf)")
    p.add_argument("--asf", default=None, metavar="SKELETON.asf",
                   help=".amc: the ASF skeleton the take was converted from; each bone's "
                        "own dofs are written, in its dof order")
    p.add_argument("--drop", action="store_true",
                   help=".amc: where a pose turns a bone about an axis its dofs lack (after "
                        "a retarget or an edit), write what its dofs can express instead of "
                        "refusing")
    p.add_argument("--order", type=str.upper, choices=list(ROTATION_ORDERS), default=None,
                   help="rotation channel order, BVH's listed-matrix convention (ZXY is "
                        "Rz · Rx · Ry; default: the source BVH's own order when the take "
                        "came from BVH, else ZXY, the most widely read)")
    p.add_argument("--meters-per-unit", type=_positive_float, default=None, metavar="M",
                   help="the file's length unit in metres (default: .bvh 0.01, centimetres; "
                        ".fbx the stage's own, written as its UnitScaleFactor)")
    p.add_argument("--up-axis", type=str.upper, choices=["Y", "Z"], default=None,
                   help="the file's up axis (default: .bvh Y, what every BVH reader "
                        "assumes, so a Z-up stage is turned upright on the way out; .fbx the "
                        "stage's own, written in its axis system); .amc is always written "
                        "in its ASF's own frame")
    p.add_argument("--fbx-ascii", action="store_true",
                   help=".fbx: write ASCII FBX 7.4 instead of binary")
    p.add_argument("--fbx-version", type=int, choices=[7400, 7500, 7700], default=7400,
                   help=".fbx: the binary FBX version (default 7400, which every FBX "
                        "reader takes; 7500 and later use 64-bit records)")
    p.add_argument("--mesh", action="store_true",
                   help=".fbx: also write the skinned figure mesh (the take's own, or the "
                        "character's for a retarget) in its bind pose, with one cluster per "
                        "joint and a bind pose")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    _add_allow(p, stale=True)
    _add_progress(p)
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("relink", help="point a layer at a source that moved or was renamed",
                       description="Rewrite LAYER (a retime, edit or retarget layer) in "
                                   "place, atomically, so that it refers to its source, take "
                                   "or map where it is now (by a relative path, as it was "
                                   "written). Each new file must be the one the layer was "
                                   "made from: its sha256 is checked against the layer's "
                                   "record.",
                       epilog="example: mocap2usd relink walk.late.usda --source "
                              "takes/walk.usdc")
    p.add_argument("layer", help="the retime, edit or retarget layer to rewrite")
    p.add_argument("--source", default=None, metavar="FILE",
                   help="the layer it sits on: the take of a retime or edit, the character "
                        "asset of a retarget")
    p.add_argument("--take", default=None, metavar="FILE", help="a retarget's take")
    p.add_argument("--map", default=None, metavar="FILE", help="a retarget's joint map")
    p.add_argument("--force", action="store_true",
                   help="relink to a file whose bytes differ from the recorded source (a "
                        "re-made take); the layer then reads as stale until its --refresh")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    p.set_defaults(func=cmd_relink)

    p = sub.add_parser("blender-addon", help="write the Blender add-on that keys contacts "
                                             "and root motion on USD import",
                       description="Write mocap2usd's Blender add-on (one .py file, for "
                                   "Blender 4.2 and later).\n\n"
                                   "Installed and enabled, it hooks every USD import (File > "
                                   "Import > Universal\nScene Description) and, on what "
                                   "mocap2usd wrote:\n"
                                   "  - keys the contacts (edit --contacts) as 0/1 float "
                                   "properties of the\n    armature data;\n"
                                   "  - replaces the root motion's Transform Cache constraint "
                                   "(edit --in-place\n    --root-motion) by location, "
                                   "rotation and scale keys;\n"
                                   "  - sets the scene's frame rate to the take's "
                                   "timeCodesPerSecond.\n"
                                   "Blender's own importer keys neither contacts nor root "
                                   "motion, and ignores the rate.",
                       epilog="install it in Blender: Edit > Preferences > Add-ons > "
                              "(the menu at the top right)\nInstall from Disk, pick the file, "
                              "tick it; or from a script:\n"
                              "  bpy.ops.preferences.addon_install(filepath=FILE)\n"
                              "  bpy.ops.preferences.addon_enable(module="
                              "'mocap2usd_usd_import')\n\n"
                              "example: mocap2usd blender-addon -o ~/Downloads",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default=".", metavar="PATH",
                   help="a folder (the file keeps its name, mocap2usd_usd_import.py) or a "
                        ".py file named as a Python module (default: the current folder)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=cmd_blender_addon)

    p = sub.add_parser("inspect", help="what a take, layer or shot (or an FBX file) holds",
                       description="Print the layer stack (and which layer supplies the "
                                   "animation samples), frame range, fps, units and figure "
                                   "height, time samples per attribute, the joint tree, "
                                   "provenance and retime records, and a validation summary. "
                                   "Of an FBX file: its format, axes, unit, frame rate, "
                                   "animation stacks and skeleton.")
    p.add_argument("file", help="a take, or any retime, edit or retarget layer or "
                                 "shot over one; or an FBX file")
    p.add_argument("--json", action="store_true", help="print it all as JSON")
    _add_progress(p, summary=False)
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("preview", help="draw a take as a PNG contact sheet or a GIF",
                       description="Render the figure from the USD itself (joint positions "
                                   "evaluated through UsdSkel). .png: a contact sheet of "
                                   "frames with frame numbers and a ground grid; .gif: an "
                                   "animation. Needs mocap2usd[preview] (matplotlib).")
    p.add_argument("file", help="a take, or any retime, edit or retarget layer or "
                                 "shot over one")
    p.add_argument("-o", "--output", required=True, help="OUT.png or OUT.gif")
    p.add_argument("--frames", type=_frame_list, default=None, metavar="F1,F2,...",
                   help="contact-sheet frames (time codes), e.g. 1,150,300")
    p.add_argument("--every", type=int, default=None, metavar="N",
                   help="contact sheet: every Nth frame of the range")
    p.add_argument("--view", choices=list(VIEWS), default=VIEWS[0],
                   help="camera: front (along -Z), side (along -X), top (down -Y) or persp "
                        "(default front)")
    p.add_argument("--compare", default=None, metavar="OTHER",
                   help="draw a second take (e.g. a retime of this one) in another colour")
    p.add_argument("--trail", default=None, metavar="JOINT",
                   help="draw this joint's path over the range (e.g. rhand)")
    p.add_argument("--follow", action=argparse.BooleanOptionalAction, default=None,
                   help="keep the figure centred in every panel or GIF frame at one scale "
                        "(default: on in the front and side views when the take travels "
                        "further than its own size, so a walker is not a speck on its "
                        "path; --no-follow frames the whole path)")
    p.add_argument("--range", type=_range, default=None, metavar="A:B",
                   help="frames A..B (GIF frames; contact-sheet range for --every and --trail)")
    p.add_argument("--step", type=int, default=1, metavar="N",
                   help="GIF: every Nth frame of the range (default 1: all)")
    p.add_argument("--fps", type=_positive_float, default=None,
                   help="GIF playback rate (default: the take's frame rate / --step); GIF "
                        "delays are whole hundredths of a second, and many viewers slow "
                        "delays under 20 ms, so --step 3 suits a 120 fps take")
    p.add_argument("--timemap", action="store_true",
                   help="draw FILE's time map instead (FILE must be a retime layer): output "
                        "frame against the source frame it shows, from the layer's own "
                        "record (stacked retimes: composed down to the original), keys "
                        "marked, holds and reversed spans coloured, the identity line for "
                        "reference; .png only")
    p.add_argument("--size", type=_size, default=None, metavar="WxH",
                   help="image size in pixels (default 320 per sheet panel, 480x480 GIF)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    _add_allow(p, stale=True)
    _add_progress(p)
    p.set_defaults(func=cmd_preview)
    return parser


def _pair(form: str, example: str):
    """An argparse type for ``A:B`` pairs of numbers, named ``form`` in its messages."""
    def parse(text):
        try:
            a, b = text.split(":")
            return float(a), float(b)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not {form} (like {example})") \
                from None
    return parse


_key = _pair("SRC:DST (a source and an output frame)", "150:160")
_hold = _pair("FRAME:COUNT (a source frame and a number of frames)", "150:20")
_range = _pair("A:B (two frame numbers)", "100:200")


def _loop(text):
    if text.strip().lower() == "auto":
        return "auto"
    return _pair("A:B (two frames) or auto", "100:292")(text)


def _two_names(text):
    names = [n.strip() for n in text.split(",")]
    if len(names) != 2 or not all(names):
        raise argparse.ArgumentTypeError(f"'{text}' is not two joint names LEFT,RIGHT (like "
                                         f"lfoot,rfoot)")
    return tuple(names)


def _frame_list(text):
    try:
        frames = [float(f) for f in text.split(",") if f.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a list of frames like 1,150,300") \
            from None
    if not frames:
        raise argparse.ArgumentTypeError("no frames given")
    return frames


def _size(text):
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not WxH in pixels, like 800x600") \
            from None
    if w < 16 or h < 16 or w > 20000 or h > 20000:
        raise argparse.ArgumentTypeError(f"'{text}': sizes from 16 to 20000 pixels")
    return w, h


def cmd_retime(args) -> int:
    from .commands.retime import refresh, retime
    if args.refresh is not None:
        given = [flag for flag, used in (
            ("TAKE", args.take is not None), ("--output", args.output is not None),
            ("--key", bool(args.key)), ("--speed", args.speed is not None),
            ("--offset", args.offset is not None), ("--range", args.range is not None),
            ("--rate", args.rate is not None), ("--hold", bool(args.hold)),
            ("--reverse", args.reverse), ("--no-keep-ends", not args.keep_ends),
            ("--curve", args.curve != CURVES[0]), ("--mode", args.mode != MODES[0])) if used]
        if given:
            raise UsageError(f"--refresh remakes a layer from its own record; it takes no "
                             f"{given[0]} (make a new retime for other timing)")
        result = refresh(args.refresh)
    else:
        if args.take is None or args.output is None:
            raise UsageError("give TAKE and -o OUTPUT (or --refresh LAYER)")
        result = retime(args.take, args.output, keys=args.key, speed=args.speed,
                        offset=args.offset, range=args.range, keep_ends=args.keep_ends,
                        curve=args.curve, mode=args.mode, rate=args.rate, holds=args.hold,
                        reverse=args.reverse, allow_single_frame=args.allow_single_frame,
                        allow_stale=args.allow_stale, allow_long=args.allow_long,
                        force=args.force)
    return _report(args, result, f"wrote {result.output}: {result.mode} ({result.curve}) over "
                                 f"{result.source}, frames {result.start:g}-{result.end:g} "
                                 f"({result.frames}), {result.seconds:.2f} s")


def cmd_edit(args) -> int:
    from .commands.edit import edit, refresh
    if args.refresh is not None:
        given = [flag for flag, used in (
            ("TAKE", args.take is not None), ("--output", args.output is not None),
            ("--in-place", args.in_place is not None), ("--root-motion", args.root_motion),
            ("--yaw-smooth", args.yaw_smooth is not None), ("--mirror", args.mirror),
            ("--mirror-map", args.mirror_map is not None),
            ("--mirror-axis", args.mirror_axis != "auto"), ("--loop", args.loop is not None),
            ("--blend", args.blend is not None), ("--cycles", args.cycles != 1),
            ("--contacts", args.contacts), ("--feet", args.feet is not None),
            ("--plant", args.plant), ("--floor", args.floor is not None)) if used]
        if given:
            raise UsageError(f"--refresh remakes a layer from its own record; it takes no "
                             f"{given[0]}")
        result = refresh(args.refresh)
    else:
        if args.take is None or args.output is None:
            raise UsageError("give TAKE and -o OUTPUT (or --refresh LAYER)")
        if args.floor is not None and not args.plant:
            raise UsageError("--floor goes with --plant")
        floor = {"auto": "auto", "none": None}.get((args.floor or "auto").lower(),
                                                    args.floor)
        result = edit(args.take, args.output, in_place=args.in_place,
                      root_motion=args.root_motion or False, yaw_smooth=args.yaw_smooth,
                      mirror=args.mirror, mirror_map=args.mirror_map,
                      mirror_axis=args.mirror_axis, loop=args.loop, blend=args.blend,
                      cycles=args.cycles, contacts=args.contacts, feet=args.feet,
                      plant=args.plant, floor=floor,
                      allow_stale=args.allow_stale, allow_long=args.allow_long,
                      force=args.force)
    lines = [f"wrote {result.output}: {', '.join(result.operations)} over {result.source}, "
             f"frames {result.start:g}-{result.end:g} ({result.frames}), "
             f"{result.seconds:.2f} s" + ("" if result.motion_written else
                                         "; the contact series only (the motion is the "
                                         "source's, unchanged)")]
    if result.loop:
        lp = result.loop
        auto = ", chosen by --loop auto" if lp["request"] == "auto" else ""
        lines.append(f"loop: a cycle of {lp['frames']} frames, {lp['start']:g}-{lp['end']:g} "
                     f"({lp['seconds']:.2f} s{auto}; distance {lp['distance']:.4g}; seam "
                     f"acceleration {lp['seam']:.2g}x the cycle's 99th percentile; each pose "
                     f"once, frame {lp['end'] + 1:g} would be {lp['start']:g} again), blend "
                     f"{lp['blend']} frames ({lp['method']}), {lp['cycles']} "
                     f"cycle{'s' if lp['cycles'] != 1 else ''}")
    if getattr(result, "plant", None):
        pl = result.plant
        lines.append("plant: feet held through " + ", ".join(
            f"{v} flat contacts ({k})" for k, v in pl["contacts"].items()) +
            f"; root down by up to {pl['hip_drop_max']:.3g}")
        if pl.get("floor"):
            fl = pl["floor"]
            lifted = [f"{k} {v['frames']} frames, up to {v['most']:.3g}"
                      for k, v in fl["raised"].items() if v["frames"]]
            lines.append(f"floor: soles held at height {fl['height']:.4g}"
                         f"{' (found from the flat frames)' if fl['request'] == 'auto' else ''}"
                         f"; lifted off it: {', '.join(lifted) if lifted else 'never'}"
                         + (f" (eased on and off over {fl['ease_seconds']:g} s)"
                            if lifted and fl.get("ease_seconds") else ""))
    if result.mirror:
        lines.append(f"mirror: across the plane normal to {result.mirror['axis']}, "
                     f"{result.mirror['pairs']} joint pairs")
    if result.contacts:
        for side, spans in result.contacts.items():
            lines.append(f"contacts {side}: {_contact_summary(spans)}")
    if result.root_motion:
        lines.append(f"root motion: {result.root_motion}"
                     + (" (the take root's own xformOps, after its own)"
                        if result.root_motion_on == "root" else ""))
    if getattr(result, "held", None):
        lines.append(f"held still: {', '.join(result.held)} (moved over time: that motion "
                     f"is in the root joints now)")
    return _report(args, result, "\n".join(lines))


#: Contact intervals listed in full by the summary line; past this, the first few and a
#: count (--json lists them all).
CONTACTS_LISTED = 6


def _contact_summary(spans) -> str:
    """A foot's contact intervals for the summary: all of a few; of many, the count, the
    longest and the first few."""
    if not spans:
        return "none"
    text = ", ".join(f"{a:g}-{b:g}" for a, b in spans[:CONTACTS_LISTED])
    if len(spans) <= CONTACTS_LISTED:
        return text
    a, b = max(spans, key=lambda s: s[1] - s[0])
    return (f"{len(spans)} contacts, the longest {a:g}-{b:g}; the first: {text}, ... "
            f"(--json lists them all)")


def cmd_retarget(args) -> int:
    from .commands.retarget import refresh, retarget
    if args.refresh is not None:
        given = [flag for flag, used in (
            ("TAKE", args.take is not None), ("--output", args.output is not None),
            ("--to", args.to is not None), ("--map", args.map is not None),
            ("--skeleton", args.skeleton is not None),
            ("--no-flat-feet", not args.flat_feet),
            ("--no-rest-hands", not args.rest_hands),
            ("--write-map", args.write_map is not None),
            ("--plant/--no-plant", args.plant is not None)) if used]
        if given:
            raise UsageError(f"--refresh remakes a layer from its own record; it takes no "
                             f"{given[0]}")
        result = refresh(args.refresh)
    else:
        missing = [flag for flag, value in (("TAKE", args.take), ("-o OUTPUT", args.output),
                                            ("--to CHARACTER", args.to), ("--map MAP", args.map))
                   if value is None]
        if missing:
            raise UsageError(f"give {', '.join(missing)} (or --refresh LAYER)")
        result = retarget(args.take, args.output, to=args.to, map=args.map,
                          skeleton=args.skeleton, flat_feet=args.flat_feet,
                          rest_hands=args.rest_hands,
                          plant=args.plant, write_map=args.write_map,
                          allow_stale=args.allow_stale,
                          force=args.force)
    if result.map_conventions and not args.json and not args.quiet:
        # the pairs auto found, for the user to check (and --write-map to keep)
        print(f"map auto: {result.map_conventions[0]} -> {result.map_conventions[1]}, "
              f"{len(result.map_joints)} joints:")
        for k, v in result.map_joints.items():
            print(f"  {k} -> {v}")
    return _report(args, result, f"wrote {result.output}: {result.take} on {result.skeleton} "
                                 f"of {result.character} ({result.mapped} of {result.joints} "
                                 f"joints mapped, legs x{result.leg_ratio:.4g}), frames "
                                 f"{result.start:g}-{result.end:g} ({result.frames}), "
                                 f"{result.seconds:.2f} s"
                                 + ("; feet planted through " + ", ".join(
                                     f"{v} contacts ({k})"
                                     for k, v in result.plant["contacts"].items())
                                    + f", hips down by up to {result.plant['hip_drop_max']:.3g}"
                                    if result.plant else "")
                                 + ("; lifted off the floor: " + ", ".join(
                                     f"{k} in {v['frames_raised']} frames (by up to "
                                     f"{v['most_raised']:.3g})"
                                     for k, v in result.floor.items() if v["frames_raised"])
                                    if any(v["frames_raised"] for v in result.floor.values())
                                    else "")
                                 + (f"; wrote the shipped {result.shipped_character} "
                                    f"character as {result.character}"
                                    if result.wrote_character else ""))


def _cli_text(text) -> str:
    """A message of the library's in the command line's words (flags for parameters)."""
    return text.for_cli(FLAGS) if hasattr(text, "for_cli") else str(text)


def _report(args, result, text):
    """Warnings to stderr; the summary as JSON (``--json``) or as one line of text (none
    with ``--quiet``)."""
    for w in getattr(result, "warnings", []):
        print(_cli_text(w), file=sys.stderr)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    elif not getattr(args, "quiet", False):
        print(text)
    return EXIT_OK


def _add_progress(parser, summary: bool = True) -> None:
    """--quiet and --progress, for a command whose work can take more than a moment."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--quiet", action="store_true",
                       help="no progress bar" + (" and no summary line (warnings, errors "
                                                 "and --json still print)" if summary else ""))
    group.add_argument("--progress", action="store_true",
                       help="show the progress bar even when stderr is not a terminal "
                            "(default: only on a terminal)")


def _progress_shown(args) -> bool:
    if getattr(args, "quiet", False):
        return False
    if getattr(args, "progress", False):
        return True
    return hasattr(sys.stderr, "isatty") and sys.stderr.isatty()


def _convert_options(args) -> ConvertOptions:
    return ConvertOptions(fps=args.fps, units=args.units, meters_per_unit=args.meters_per_unit,
                          proxy=args.proxy, missing=args.missing, gaps=args.gaps,
                          proxy_purpose=args.proxy_purpose, joint_orient=args.joint_orient,
                          rate=args.rate, start_frame=args.start_frame,
                          up_axis=args.up_axis, ground=args.ground, origin=args.origin)


def cmd_convert(args) -> int:
    from .commands.convert import convert
    result = convert(args.asf, args.amc, args.output, _convert_options(args),
                     force=args.force, validate=args.validate, name=args.name,
                     allow_long=args.allow_long, take=args.take)
    return _report(args, result, f"wrote {result.output}: {result.name}, {result.frames} "
                                 f"frames ({result.start:g}-{result.end:g}), "
                                 f"{result.joints} joints, {result.rate:g} fps, {result.units} "
                                 f"(metersPerUnit {result.meters_per_unit:g}), figure "
                                 f"{result.height_m:.2f} m, {result.seconds:.2f} s")


def cmd_validate(args) -> int:
    from .usd.validate import validate_file
    if Path(args.file).is_dir():
        raise IsADirectoryError(21, "Is a directory", args.file)
    if not Path(args.file).is_file():
        raise FileNotFoundError(2, "No such file or directory", args.file)
    from .usd.stage import STAGE_KINDS
    findings, kind = validate_file(args.file, ours_only=args.ours_only, with_kind=True)
    errors = [f for f in findings if f.is_error]
    if args.json:
        print(json.dumps({"file": args.file, "kind": kind, "errors": len(errors),
                          "findings": [f.__dict__ for f in findings]}, indent=2))
    else:
        for f in findings:
            print(f)
        judged = f" ({STAGE_KINDS[kind]})" if kind else ""
        print(f"{args.file}{judged}: {len(errors)} error{'s' if len(errors) != 1 else ''}, "
              f"{len(findings) - len(errors)} other finding"
              f"{'s' if len(findings) - len(errors) != 1 else ''}")
    return EXIT_INPUT if errors else EXIT_OK


def cmd_batch(args) -> int:
    from .commands.batch import batch
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"<<jobs>> must be at least 1, not {args.jobs}")
    report = batch(args.input_dir, args.output, asf=args.asf, jobs=args.jobs,
                   fmt=args.format, force=args.force, dry_run=args.dry_run,
                   dask_scheduler=args.dask_scheduler, index=args.index, quiet=args.quiet,
                   settings=False if args.no_settings else args.settings, update=args.update,
                   show_bar=_progress_shown(args),
                   options=_convert_options(args))
    for w in report.warnings:
        print(_cli_text(w), file=sys.stderr)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    elif args.dry_run:
        for t in report.takes:
            print(f"{t.name}\t{t.asf or '-'}\t"
                  f"{t.output if t.status == 'planned' else 'unpaired: ' + _cli_text(t.error)}")
    else:
        warned = 0
        for t in report.takes:
            if t.status in ("failed", "unpaired"):
                print(f"{t.status}: {t.name}: {_cli_text(t.error)}", file=sys.stderr)
            for w in t.warnings if t.status == "converted" else []:
                # a take that came out 4.6 m tall converted, but not as it should
                print(f"{t.name}: {_cli_text(w)}", file=sys.stderr)
                warned += 1
        if not args.quiet:
            print(report.summary_line() + (f"; {warned} warning{'s' if warned != 1 else ''} "
                                           f"(above, and in report.md)" if warned else ""))
    if args.dry_run:          # a plan: it fails only when nothing could be converted
        return EXIT_OK if report.count("planned") else EXIT_INPUT
    return EXIT_OK if report.ok else EXIT_INPUT


def cmd_export(args) -> int:
    from .commands.export import export_amc, export_bvh, export_fbx
    suffix = Path(args.output).suffix.lower()
    if suffix not in (".bvh", ".amc", ".fbx"):
        raise UsageError(f"{args.output}: export writes .bvh, .fbx, or .amc with --asf")
    fbx_only = [f for f, on in (("--fbx-ascii", args.fbx_ascii), ("--mesh", args.mesh),
                                ("--fbx-version", args.fbx_version != 7400)) if on]
    if fbx_only and suffix != ".fbx":
        raise UsageError(f"{fbx_only[0]} is for .fbx output, not {suffix}")
    if suffix == ".fbx":
        other = [f for f, on in (("--order", args.order is not None),
                                 ("--asf", args.asf is not None), ("--drop", args.drop)) if on]
        if other:
            raise UsageError(f"{other[0]} is for {'.bvh' if other[0] == '--order' else '.amc'} "
                             f"output, not .fbx (an FBX holds each joint's rotation order "
                             f"itself)")
        result = export_fbx(args.take, args.output, up_axis=args.up_axis,
                            meters_per_unit=args.meters_per_unit, ascii=args.fbx_ascii,
                            mesh=args.mesh, version=args.fbx_version,
                            allow_stale=args.allow_stale, force=args.force)
        return _report(args, result, f"wrote {result.output}: {result.frames} frames, "
                                     f"{result.joints} joints, {result.fps:g} fps, "
                                     f"{result.up_axis}-up, {result.seconds:.2f} s")
    if Path(args.output).suffix.lower() == ".amc":
        if args.asf is None:
            raise UsageError("an .amc export needs --asf, the skeleton the take came from")
        result = export_amc(args.take, args.output, asf=args.asf, drop=args.drop,
                            allow_stale=args.allow_stale, force=args.force)
        return _report(args, result, f"wrote {result.output}: {result.frames} frames, "
                                     f"{result.joints} bones, {result.seconds:.2f} s")
    result = export_bvh(args.take, args.output, order=args.order,
                        meters_per_unit=args.meters_per_unit or 0.01,
                        up_axis=args.up_axis or "Y",
                        allow_stale=args.allow_stale, force=args.force)
    return _report(args, result, f"wrote {result.output}: {result.frames} frames, "
                                 f"{result.joints} joints, {result.fps:g} fps, "
                                 f"{result.order} rotations, {result.up_axis}-up, "
                                 f"{result.seconds:.2f} s")


def cmd_relink(args) -> int:
    from .usd.layering import relink
    changes = relink(args.layer, source=args.source, take=args.take, joint_map=args.map,
                     force=args.force)
    if args.json:
        print(json.dumps({"layer": args.layer, "changes": changes}, indent=2))
    else:
        print(f"relinked {args.layer}: " + ", ".join(f"{what} {old} -> {new}"
                                                      for what, (old, new) in changes.items()))
    return EXIT_OK


def cmd_blender_addon(args) -> int:
    from .shipped import write_blender_addon
    out = write_blender_addon(args.output, force=args.force)
    print(f"wrote {out}: in Blender, Edit > Preferences > Add-ons > Install from Disk, "
          f"then tick it")
    return EXIT_OK


def cmd_inspect(args) -> int:
    from .commands.inspection import format_report, inspect_take
    from .files import sniff
    if sniff(args.file) == "fbx":
        from .commands.inspection import format_fbx_report, inspect_fbx
        info = inspect_fbx(args.file)
        print(json.dumps(info, indent=2) if args.json else format_fbx_report(info))
        return EXIT_OK
    info = inspect_take(args.file)
    print(json.dumps(info, indent=2) if args.json else format_report(info))
    return EXIT_INPUT if info["validation"]["errors"] else EXIT_OK


def cmd_preview(args) -> int:
    from .commands.preview import preview, preview_timemap
    if args.timemap:
        result = preview_timemap(args.file, args.output, size=args.size, force=args.force)
        return _report(args, result, f"wrote {result.output}: time map, {len(result.data['keys'])}"
                                     f" keys, {result.width}x{result.height}")
    result = preview(args.file, args.output, frames=args.frames, every=args.every,
                     view=args.view, compare=args.compare, trail=args.trail, fps=args.fps,
                     range=args.range, step=args.step, size=args.size, follow=args.follow,
                     allow_stale=args.allow_stale, force=args.force)
    n = len(result.frames)
    return _report(args, result, f"wrote {result.output}: {result.kind}, {n} frame"
                                 f"{'s' if n != 1 else ''}, {result.width}x{result.height}, "
                                 f"{result.view} view"
                                 + (", following the figure" if result.follow else ""))


class _UsdSaid:
    """Around a command: what the USD library says (warnings USD would print raw, C++
    file names and all) is kept and reported after the command's own output, one line
    each, as ``mocap2usd COMMAND: USD: ...``."""

    def __init__(self, command):
        self.command, self.said, self._cm = command, [], None

    def __enter__(self):
        if self.command != "batch":        # batch's workers are processes of their own
            from .usd.stage import usd_diagnostics
            self._cm = usd_diagnostics()
            self.said = self._cm.__enter__()
        return self

    def __exit__(self, *exc):
        if self._cm is not None:
            self._cm.__exit__(*exc)
        return False

    def report(self):
        for text in self.said:
            print(f"mocap2usd {self.command}: USD: {text}", file=sys.stderr)


def _silence_stdout():
    """After a closed pipe (``mocap2usd inspect … | head``): send the rest to /dev/null so
    the interpreter's final flush does not complain."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _preload() -> None:
    """Import numpy and the USD modules every command uses while a SIGTERM is deferred:
    USD's module loader catches what an import raises and prints it as a warning."""
    import numpy  # noqa: F401
    from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, UsdUtils, UsdValidation, Vt  # noqa


def _on_sigterm(signum, frame):
    # unwind like Ctrl-C, so every temporary file is removed on the way out; the request is
    # kept too, in case the exception is swallowed by what it interrupts
    from .files import on_termination
    on_termination(signum, frame)


def main(argv=None) -> int:
    """Run the command line; returns the exit code (0 done, 1 bad input or a failed result,
    2 unusable arguments; 130/143 when interrupted or terminated)."""
    import signal
    from .files import deferred_termination, return_freed_memory
    parser = build_parser()
    with deferred_termination():
        args, extra = parser.parse_known_args(argv)
        if extra:               # the command's own usage and options, not the top level's
            commands = next(a for a in parser._actions
                            if isinstance(a, argparse._SubParsersAction))
            commands.choices[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
        _preload()
    return_freed_memory()
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:                 # not the main thread: leave signals alone
        previous = None
    said = _UsdSaid(args.command)
    import warnings
    try:
        with said, warnings.catch_warnings():
            # numpy's RuntimeWarnings about values our checks then refuse in a message of
            # their own would only come before that message
            warnings.simplefilter("ignore", RuntimeWarning)
            from .progress import shown
            # batch draws its own bar of takes (its workers are other processes)
            with shown(args.command, _progress_shown(args) and args.command != "batch"):
                code = args.func(args)
        from .files import check_terminated
        check_terminated()
        return code
    except UsageError as e:
        print(f"mocap2usd {args.command}: error: {e.for_cli(FLAGS)}", file=sys.stderr)
        return EXIT_USAGE
    except ParseError as e:
        print(e.for_cli(FLAGS), file=sys.stderr)
        return EXIT_INPUT
    except ConversionError as e:
        print(f"mocap2usd {args.command}: error: {e.for_cli(FLAGS)}", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_OK
    except OSError as e:
        from .files import WRITE_ERRNOS
        writing = e.errno in WRITE_ERRNOS
        name = e.filename if getattr(e, "filename", None) else (
            getattr(args, "output", None) if writing else None) or str(e)
        what = e.strerror or type(e).__name__
        if isinstance(e, IsADirectoryError) or (name and Path(str(name)).is_dir()):
            what = "is a directory, not a file"
        print(f"mocap2usd {args.command}: error: cannot {'write' if writing else 'read'} "
              f"{name}: {what}", file=sys.stderr)
        return EXIT_INPUT
    except UnicodeDecodeError:
        print(f"mocap2usd {args.command}: error: USD reported a problem in a message that is "
              f"not text (a damaged file?)", file=sys.stderr)
        return EXIT_INPUT
    except MemoryError:
        print(f"mocap2usd {args.command}: error: out of memory (is the take, or the retime "
              f"asked for, very long?)", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("mocap2usd: interrupted", file=sys.stderr)
        return 130
    except Exception as e:         # a USD error we did not anticipate: a message, not a trace
        from pxr import Tf
        if not isinstance(e, Tf.ErrorException):
            raise
        from .usd.stage import usd_error_text
        text = usd_error_text(e)
        out = getattr(args, "output", None)
        for cause in ("No space left on device", "Read-only file system",
                      "Disk quota exceeded", "File too large"):
            if cause in text:          # a failed save: say which file, not USD's trace
                print(f"mocap2usd {args.command}: error: cannot write {out or 'the output'}: "
                      f"{cause}", file=sys.stderr)
                return EXIT_INPUT
        if len(text) > 300:
            text = text[:297] + "..."
        print(f"mocap2usd {args.command}: error: USD: {text}", file=sys.stderr)
        return EXIT_INPUT
    finally:
        said.report()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
