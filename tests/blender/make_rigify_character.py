"""Make the Rigify test character with Blender itself (the ``bpy`` wheel, in its own venv):

    .blender-venv/bin/python tests/blender/make_rigify_character.py OUT.usdc

Rigify's human metarig (Blender's own, its rest pose and proportions), a simple mesh bound to
it (one box along each bone, rigidly weighted to that bone), exported by Blender's own USD
exporter: Z up, metres, +Y along each bone, joints named like ``thigh_L``. The committed
``mocap2usd/characters/rigify.usdc`` (``--to rigify``) is this script's output.
"""

import sys

import bpy  # noqa: I001  (bpy first: it puts Blender's own modules on the path)
import addon_utils
import bmesh
from mathutils import Vector


def main(out):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    rig = bpy.context.active_object
    rig.name = "metarig"
    bpy.ops.object.mode_set(mode="OBJECT")

    mesh = bpy.data.meshes.new("body")
    body = bpy.data.objects.new("body", mesh)
    bpy.context.scene.collection.objects.link(body)
    bm = bmesh.new()
    groups = []
    for bone in rig.data.bones:
        head, tail = Vector(bone.head_local), Vector(bone.tail_local)
        axis = tail - head
        if axis.length < 1e-6:
            continue
        # a box a fifth as thick as it is long, along the bone in its own frame
        x, z = bone.x_axis.normalized(), bone.z_axis.normalized()
        r = max(axis.length * 0.1, 0.004)
        verts = []
        for end in (head, tail):
            for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                verts.append(bm.verts.new(end + x * (sx * r) + z * (sz * r)))
        for face in ((0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3),
                     (3, 7, 4, 0)):
            bm.faces.new([verts[i] for i in face])
        groups.append((bone.name, verts))
    bm.verts.index_update()
    index = {name: [v.index for v in verts] for name, verts in groups}
    bm.to_mesh(mesh)
    bm.free()
    for name, ids in index.items():
        vg = body.vertex_groups.new(name=name)
        vg.add(ids, 1.0, "REPLACE")
    body.parent = rig
    mod = body.modifiers.new("Armature", "ARMATURE")
    mod.object = rig

    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.wm.usd_export(filepath=out, selected_objects_only=False, export_animation=False,
                          export_armatures=True, export_materials=False)
    print(f"wrote {out}: {len(rig.data.bones)} bones, {len(mesh.vertices)} vertices")


if __name__ == "__main__":
    main(sys.argv[1])
