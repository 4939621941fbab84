"""mocap2usd's Blender add-on: keys what Blender's USD importer leaves unkeyed.

Blender's own USD importer (5.0, 4.5 LTS) keys a take's skeleton animation but makes a
custom property holding one value (the first frame's) of each time-sampled custom attribute,
and gives an animated Xform a Transform Cache constraint, which plays but holds no keys.
Installed and enabled (Preferences > Add-ons > Install from Disk, this file), this add-on
hooks every USD import (``bpy.types.USDHook``) and, on what mocap2usd wrote:

- **contacts** (``mocap2usd edit --contacts``: the Skeleton's bool attributes
  ``mocap2usd:contact:left`` and ``:right``): the armature data's custom property of each
  becomes a float, 0 or 1, keyed (constant interpolation) wherever the USD value changes, so
  at every frame it is the USD sample there;
- **root motion** (``mocap2usd edit --in-place --root-motion``: the Xform
  ``<Take>_RootMotion``, or with ``--root-motion root`` the take root itself): its Empty's
  Transform Cache constraint is replaced by keys of its location, rotation (XYZ Euler,
  radians, continuous) and scale at every time sample, the transform the constraint
  played;
- **frame rate**: where the stage's root layer was written by mocap2usd, the scene's frame
  rate is set to the stage's ``timeCodesPerSecond`` (Blender keys on time codes and would
  otherwise play a 120 fps take at its own rate).

Frames are USD time codes, as the importer keys the skeleton. Nothing else is changed.
This file runs inside Blender only (it imports ``bpy`` and Blender's own ``pxr``); write a
copy with ``mocap2usd blender-addon -o DIR``.
"""

bl_info = {
    "name": "mocap2usd: keys for contacts and root motion",
    "author": "mocap2usd",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > Universal Scene Description",
    "description": "Keys mocap2usd contacts and root motion on USD import, and sets the "
                   "scene's frame rate to the take's",
    "category": "Import-Export",
}

import os
import sys

import bpy

__all__ = ["MOCAP2USD_USDHook", "apply", "last_import", "register", "unregister"]

CONTACT_NAMESPACE = "mocap2usd:contact:"
ROOT_MOTION_SUFFIX = "_RootMotion"
ROOT_MOTION_OP = "mocap2usd_root_motion"


def _ensure_pxr():
    """Blender's own ``pxr`` (the app has it on ``sys.path``; the ``bpy`` module from PyPI
    ships it beside its scripts without). Raises ImportError naming where it looked."""
    try:
        import pxr  # noqa: F401
        return
    except ImportError:
        pass
    lib = os.path.join(bpy.utils.resource_path("LOCAL"), "python", "lib")
    if os.path.isdir(lib):
        for name in sorted(os.listdir(lib)):
            site = os.path.join(lib, name, "site-packages")
            if os.path.isdir(os.path.join(site, "pxr")):
                sys.path.append(site)
    try:
        import pxr  # noqa: F401,F811
    except ImportError as exc:
        raise ImportError("mocap2usd add-on: this Blender has no USD Python module (pxr); "
                          f"looked on sys.path and in {lib}") from exc


def _fcurves(action, slot=None):
    """F-curves of an action: a layered one's (Blender 4.4+ slotted actions), of ``slot``
    only when given (an action can animate several IDs, each through its slot), or a legacy
    one's."""
    layers = list(getattr(action, "layers", None) or [])
    if not layers:
        return list(action.fcurves)
    curves = []
    for layer in layers:
        for strip in layer.strips:
            if slot is not None:
                bag = strip.channelbag(slot)
                curves.extend(bag.fcurves if bag is not None else [])
            else:
                for bag in strip.channelbags:
                    curves.extend(bag.fcurves)
    return curves


def _key_curve(owner, data_path: str, index: int, frames, values, constant: bool):
    """Key ``owner``'s ``data_path[index]`` (index -1: a single value) at ``frames`` to
    ``values``, one F-curve, its keys set in bulk; ``constant``: constant interpolation,
    else linear."""
    owner.keyframe_insert(data_path=data_path, index=index, frame=float(frames[0]))
    ad = owner.animation_data
    curve = next(fc for fc in _fcurves(ad.action, getattr(ad, "action_slot", None))
                 if fc.data_path == data_path and fc.array_index == max(index, 0))
    points = curve.keyframe_points
    points.add(len(frames) - 1)
    co = []
    for f, v in zip(frames, values):
        co += [float(f), float(v)]
    points.foreach_set("co", co)
    # in bulk too: an enum is set by its value (handles play no part in either mode)
    mode = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[
        "CONSTANT" if constant else "LINEAR"].value
    points.foreach_set("interpolation", [mode] * len(points))
    curve.update()


def _key_contacts(prim, armature) -> list:
    """Key each ``mocap2usd:contact:*`` attribute of the Skeleton ``prim`` on ``armature``'s
    data as a 0/1 float property; the names keyed."""
    keyed = []
    holder = armature.data
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith(CONTACT_NAMESPACE) or attr.GetNumTimeSamples() == 0:
            continue
        times = attr.GetTimeSamples()
        values = [1.0 if attr.Get(t) else 0.0 for t in times]
        # a key where the value changes (and the ends): constant keys hold it between
        frames, kept = [times[0]], [values[0]]
        for i in range(1, len(times)):
            if values[i] != values[i - 1] or i == len(times) - 1:
                frames.append(times[i])
                kept.append(values[i])
        # the importer's own property (named as the attribute), now a float with keys
        holder[name] = kept[0]
        _key_curve(holder, f'["{name}"]', -1, frames, kept, constant=True)
        keyed.append(name)
    return keyed


def _matrix(m):
    """A Gf matrix (row vectors) as Blender's (column vectors)."""
    from mathutils import Matrix
    return Matrix([[m[c][r] for c in range(4)] for r in range(4)])


def _key_transform(prim, ob) -> int:
    """Replace ``ob``'s Transform Cache constraints by keys of the local transform of the
    Xform ``prim`` at each of its time samples; the number of frames keyed. An object at
    the top of the scene gets the prim's world transform behind the axis and unit
    conversion the importer put in front of it (what it holds at the stage's start, over
    the prim's transform there)."""
    from pxr import Usd, UsdGeom
    xf = UsdGeom.Xformable(prim)
    times = xf.GetTimeSamples()
    if not times:
        return 0
    top = ob.parent is None
    if top:
        start = Usd.TimeCode(prim.GetStage().GetStartTimeCode())
        convert = ob.matrix_basis @ _matrix(xf.ComputeLocalToWorldTransform(start)).inverted()
    for con in [c for c in ob.constraints if c.type == "TRANSFORM_CACHE"]:
        ob.constraints.remove(con)
    loc, rot, scale = [], [], []
    prev = None
    for t in times:
        mat = convert @ _matrix(xf.ComputeLocalToWorldTransform(t)) if top else \
            _matrix(xf.GetLocalTransformation(t))
        lo, q, sc = mat.decompose()
        e = q.to_euler("XYZ", prev) if prev is not None else q.to_euler("XYZ")
        prev = e
        loc.append(lo)
        rot.append(e)
        scale.append(sc)
    ob.rotation_mode = "XYZ"
    for path, series in (("location", loc), ("rotation_euler", rot), ("scale", scale)):
        for i in range(3):
            _key_curve(ob, path, i, times, [v[i] for v in series], constant=False)
    return len(times)


def _carries_root_motion(prim) -> bool:
    """Whether ``prim`` is a take root carrying mocap2usd's root motion as its own xformOps
    (``edit --in-place --root-motion root``)."""
    attr = prim.GetAttribute("xformOpOrder")
    return bool(attr) and any(str(op).endswith(":" + ROOT_MOTION_OP)
                              for op in (attr.Get() or []))


def _objects(prim_map, path, kind):
    return [ob for ob in prim_map.get(path, []) if isinstance(ob, bpy.types.Object) and
            ob.type == kind]


def apply(stage, prim_map, scene) -> dict:
    """What the hook does on one import: {"contacts": [(object, property)], "root_motion":
    [(object, frames)], "fps": (fps, fps_base) or None}."""
    from pxr import Sdf, UsdSkel
    done = {"contacts": [], "root_motion": [], "fps": None}
    for path, _ids in prim_map.items():
        prim = stage.GetPrimAtPath(Sdf.Path(str(path)))
        if not prim:
            continue
        if prim.IsA(UsdSkel.Skeleton):
            for arm in _objects(prim_map, path, "ARMATURE"):
                done["contacts"] += [(arm.name, p) for p in _key_contacts(prim, arm)]
        elif (prim.GetName().endswith(ROOT_MOTION_SUFFIX) and
              "mocap2usd" in (prim.GetMetadata("documentation") or "")) or \
                _carries_root_motion(prim):
            for ob in _objects(prim_map, path, "EMPTY"):
                n = _key_transform(prim, ob)
                if n:
                    done["root_motion"].append((ob.name, n))
    tcps = stage.GetTimeCodesPerSecond()
    if "mocap2usd" in stage.GetRootLayer().customLayerData and tcps > 0:
        # Blender plays fps / fps_base frames a second: 29.97 is 30 / 1.001
        fps = max(1, round(tcps))
        scene.render.fps, scene.render.fps_base = fps, fps / tcps
        done["fps"] = (scene.render.fps, scene.render.fps_base)
    return done


#: What the last import's hook did (for scripts and tests): see :func:`apply`.
last_import = {}


class MOCAP2USD_USDHook(bpy.types.USDHook):
    bl_idname = "mocap2usd_usd_import"
    bl_label = "mocap2usd: contacts and root motion as keys"
    bl_description = ("Keys mocap2usd contacts and root motion on USD import and sets the "
                      "scene's frame rate to the take's")

    @staticmethod
    def on_import(import_context):
        stage = import_context.get_stage()
        prim_map = {str(k): list(v) for k, v in import_context.get_prim_map().items()}
        last_import.clear()
        last_import.update(apply(stage, prim_map, bpy.context.scene))
        return True


def register():
    _ensure_pxr()
    bpy.utils.register_class(MOCAP2USD_USDHook)


def unregister():
    bpy.utils.unregister_class(MOCAP2USD_USDHook)
