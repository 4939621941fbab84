"""Run inside Blender's Python (the ``bpy`` wheel, never beside usd-core): import USD files
with Blender's own importer and write what it built as JSON.

    python blender_dump.py JOB.json OUT.json

JOB is a list of {"file": path or [paths], "frames": [time codes] or "keys",
"import": {importer options}} (.bvh files go through Blender's BVH importer, the rest
through its USD importer): several files are imported into one scene; "keys" asks for
the pose at every key time of the (first) armature's action.
For each file OUT holds: the objects (name, type, parent, data name, action), the scene's
fps and frame range, for the (first) armature its bones' rest heads and tails and, at each
requested frame, its pose bones' world heads and tails, the action's frame range and key
times, and for each mesh its evaluated (deformed) world vertices at each requested frame.
Positions are Blender world coordinates (after the importer's axis and unit conversion).
"""

import json
import sys

import bpy


def world(ob, v):
    p = ob.matrix_world @ v
    return [p.x, p.y, p.z]


def dump(job):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    files = job["file"] if isinstance(job["file"], list) else [job["file"]]
    result = set()
    for f in files:
        if f.lower().endswith(".bvh"):         # Blender's own BVH importer
            result |= bpy.ops.import_anim.bvh(filepath=f, **job.get("import", {}))
        else:
            result |= bpy.ops.wm.usd_import(filepath=f, **job.get("import", {}))
    scene = bpy.context.scene
    out = {"result": sorted(result), "fps": scene.render.fps,
           "fps_base": scene.render.fps_base,
           "frame_range": [scene.frame_start, scene.frame_end], "objects": {}}
    for ob in bpy.data.objects:
        ad = ob.animation_data
        out["objects"][ob.name] = {
            "type": ob.type, "parent": ob.parent.name if ob.parent else None,
            "data": ob.data.name if ob.data else None,
            "action": ad.action.name if ad and ad.action else None}
    arms = [ob for ob in bpy.data.objects if ob.type == "ARMATURE"]
    meshes = [ob for ob in bpy.data.objects if ob.type == "MESH"]
    frames = job.get("frames", [])
    if arms:
        arm = arms[0]
        bones = list(arm.data.bones)
        out["bones"] = [b.name for b in bones]
        out["rest_heads"] = [world(arm, b.head_local) for b in bones]
        out["rest_tails"] = [world(arm, b.tail_local) for b in bones]
        ad = arm.animation_data
        if ad and ad.action:
            act = ad.action
            out["action_range"] = list(act.frame_range)
            keys = set()
            for fc in _fcurves(act, getattr(ad, "action_slot", None)):
                keys.update(round(k.co[0], 6) for k in fc.keyframe_points)
            out["key_times"] = sorted(keys)
    if frames == "keys":
        frames = out.get("key_times", [])
    out["frames"] = list(frames)
    out["heads"], out["tails"], out["meshes"] = [], [], {ob.name: [] for ob in meshes}
    for t in frames:
        whole = int(t // 1)
        scene.frame_set(whole, subframe=float(t - whole))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        if arms:
            pose = arms[0].pose.bones
            out["heads"].append([world(arms[0], pose[n].head) for n in out["bones"]])
            out["tails"].append([world(arms[0], pose[n].tail) for n in out["bones"]])
        for ob in meshes:
            ev = ob.evaluated_get(depsgraph)
            mesh = ev.to_mesh()
            out["meshes"][ob.name].append([world(ev, v.co) for v in mesh.vertices])
            ev.to_mesh_clear()
    return out


def _addon():
    """mocap2usd's Blender add-on from this checkout, as a module of another name (so a test
    that installs the add-on as Blender does still gets the installed copy)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "mocap2usd" / "blender" / \
        "mocap2usd_usd_import.py"
    spec = importlib.util.spec_from_file_location("_mocap2usd_addon_for_tests", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: F-curves of an action (of one slot's), layered or legacy: the add-on's own walker.
_fcurves = _addon()._fcurves


def main():
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    job_path, out_path = args[-2], args[-1]
    with open(job_path) as fh:
        jobs = json.load(fh)
    results = [dump(job) for job in jobs]
    with open(out_path, "w") as fh:
        json.dump(results, fh)


if __name__ == "__main__":
    main()
