"""World transforms of an FBX file's nodes as the ufbx library evaluates them (its Python
bindings), printed as JSON: the tests' independent judge of the FBX transform model.

    python3 tests/fbx/ufbx_reference.py [--y-up] [--skinned] FILE T1 [T2 ...]

prints {"names": [...], "frames": [[16 numbers per node, column-major] per time]} for the
first animation stack (or the scene's default animation), node names as ufbx gives them
(the FBX model names without ``Model::``), the scene root left out; with ``--y-up``, in the
right-handed Y-up frame ufbx converts the file's axes to (its units kept); with ``--skinned``,
also "meshes": {mesh name: [[x, y, z] per vertex] per time}, the meshes as ufbx skins them
(world positions). Run in a process
of its
own: the bindings (0.0.5) crash when an evaluated scene is freed, so nothing is freed here
(the process ends instead).
"""

import gc
import json
import os
import sys

import ufbx

gc.disable()                   # freeing evaluated scenes crashes the 0.0.5 bindings
KEEP = []


def items(seq) -> list:
    """The elements of a bindings list, it and each of them kept (freeing one may crash)."""
    out = [seq[i] for i in range(len(seq))]
    KEEP.append(seq)
    KEEP.extend(out)
    return out


def main(path, times, y_up=False, skinned=False):
    scene = ufbx.load_file(path, target_axes=ufbx.axes_right_handed_y_up) if y_up else \
        ufbx.load_file(path)
    KEEP.append(scene)
    anim = scene.anim_stacks[0].anim if len(scene.anim_stacks) else scene.anim
    KEEP.append(anim)
    names = [node.name for node in items(scene.nodes) if not node.is_root]
    frames, meshes = [], {}
    for t in times:
        evaluated = scene.evaluate(anim, t, evaluate_skinning=True) if skinned else \
            scene.evaluate(anim, t)
        KEEP.append(evaluated)
        got = evaluated.nodes
        KEEP.append(got)
        row = []
        for i in range(len(got)):
            node = got[i]
            KEEP.append(node)
            if node.is_root:
                continue
            m = node.node_to_world
            KEEP.append(m)
            row.append([v for c in (m.c0, m.c1, m.c2, m.c3) for v in (c.x, c.y, c.z)])
        frames.append(row)
        if skinned:
            got_meshes = evaluated.meshes
            KEEP.append(got_meshes)
            for i in range(len(got_meshes)):
                mesh = got_meshes[i]
                KEEP.append(mesh)
                values = mesh.skinned_position.values
                KEEP.append(values)
                instances = mesh.instances
                KEEP.append(instances)
                name = instances[0].name if len(instances) else str(i)
                meshes.setdefault(name, []).append(
                    [[values[v].x, values[v].y, values[v].z] for v in range(len(values))])
    json.dump({"names": names, "frames": frames, "meshes": meshes}, sys.stdout)
    sys.stdout.flush()
    os._exit(0)                    # no teardown: the bindings crash freeing their objects


if __name__ == "__main__":
    args = sys.argv[1:]
    flags = {a for a in args if a.startswith("--")}
    args = [a for a in args if not a.startswith("--")]
    main(args[0], [float(t) for t in args[1:]], "--y-up" in flags, "--skinned" in flags)
