"""The FBX document reader: binary (32- and 64-bit records, little and big endian, plain and
zlib arrays) and ASCII files read into their node trees, on files built here byte by byte,
on Blender's own FBX exporter's output, and on the ufbx test corpus (real Maya, 3ds Max,
MotionBuilder and Blender files) where it is there."""

from __future__ import annotations

import os
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from mocap2usd.errors import ParseError
from mocap2usd.read.fbx import BINARY_MAGIC, read_fbx_document


# --- files built here ---------------------------------------------------------------------------

def _prop(value, order="<"):
    if isinstance(value, bool):
        return b"C" + struct.pack(order + "?", value)
    if isinstance(value, int):
        return b"L" + struct.pack(order + "q", value)
    if isinstance(value, float):
        return b"D" + struct.pack(order + "d", value)
    if isinstance(value, str):
        if "::" in value:                    # "Model::Hips" is stored "Hips\0\1Model"
            cls, _, name = value.partition("::")
            value = f"{name}\x00\x01{cls}"
        raw = value.encode()
        return b"S" + struct.pack(order + "I", len(raw)) + raw
    if isinstance(value, tuple):                      # (array, compress)
        arr, packed = value
        code = {np.float64: b"d", np.float32: b"f", np.int32: b"i", np.int64: b"l"}[
            arr.dtype.type]
        raw = arr.astype(arr.dtype.newbyteorder(order)).tobytes()
        body = zlib.compress(raw) if packed else raw
        return code + struct.pack(order + "III", len(arr), int(packed), len(body)) + body
    raise TypeError(value)


def _binary(nodes, version=7400, order="<"):
    """A binary FBX file of ``nodes`` [(name, [props], [children])]."""
    wide = version >= 7500
    head = struct.Struct(order + ("QQQB" if wide else "IIIB"))
    null = b"\0" * head.size

    def record(node, at):
        name, props, kids = node
        body = b"".join(_prop(p, order) for p in props)
        out_kids, pos = b"", at + head.size + len(name) + len(body)
        for kid in kids:
            chunk = record(kid, pos)
            out_kids += chunk
            pos += len(chunk)
        if kids:
            out_kids += null
        end = at + head.size + len(name) + len(body) + len(out_kids)
        return head.pack(end, len(props), len(body), len(name)) + name.encode() + body + \
            out_kids

    out = BINARY_MAGIC + bytes([0x1A, 1 if order == ">" else 0]) + struct.pack(order + "I",
                                                                             version)
    for node in nodes:
        out += record(node, len(out))
    return out + null


SCENE = [("FBXHeaderExtension", [], [("FBXVersion", [7400], [])]),
         ("Objects", [], [
             ("Model", [12345, "Model::Hips", "LimbNode"], [
                 ("Properties70", [], [("P", ["Lcl Translation", "Lcl Translation", "", "A",
                                              1.5, 2.0, -3.25], [])])]),
             ("Geometry", [7, "Geometry::Body", "Mesh"], [
                 ("Vertices", [(np.arange(9, dtype=np.float64) / 4, True)], []),
                 ("PolygonVertexIndex", [(np.array([0, 1, -3], dtype=np.int32), False)], [])])]),
         ("Connections", [], [("C", ["OO", 7, 12345], [])])]


@pytest.mark.parametrize("version,order", [(7400, "<"), (7500, "<"), (7700, "<"), (7400, ">")],
                         ids=["7400", "7500-64bit", "7700", "7400-big-endian"])
def test_a_binary_file_reads_into_its_node_tree(tmp_path, version, order):
    path = tmp_path / "scene.fbx"
    path.write_bytes(_binary(SCENE, version, order))
    doc = read_fbx_document(path)
    assert (doc.binary, doc.version, [n.name for n in doc.nodes]) == (
        True, version, ["FBXHeaderExtension", "Objects", "Connections"])
    model = doc.node("Objects").child("Model")
    assert model.props == [12345, "Model::Hips", "LimbNode"]
    assert model.child("Properties70").child("P").props[4:] == [1.5, 2.0, -3.25]
    geom = doc.node("Objects").child("Geometry")
    np.testing.assert_array_equal(geom.child("Vertices").props[0], np.arange(9) / 4)
    assert geom.child("PolygonVertexIndex").props[0].tolist() == [0, 1, -3]
    assert doc.node("Connections").child("C").props == ["OO", 7, 12345]


def test_a_truncated_binary_file_names_the_byte_it_breaks_at(tmp_path):
    whole = _binary(SCENE)
    path = tmp_path / "cut.fbx"
    path.write_bytes(whole[:200])
    with pytest.raises(ParseError) as e:
        read_fbx_document(path)
    assert str(e.value).startswith(f"{path}: at byte ")
    assert "outside the file (200 bytes)" in str(e.value) or "ends inside" in str(e.value)


def test_a_damaged_compressed_array_is_named(tmp_path):
    whole = bytearray(_binary(SCENE))
    at = whole.find(zlib.compress((np.arange(9, dtype=np.float64) / 4).tobytes()))
    whole[at + 4:at + 8] = b"\xff\xff\xff\xff"
    path = tmp_path / "bad.fbx"
    path.write_bytes(bytes(whole))
    with pytest.raises(ParseError) as e:
        read_fbx_document(path)
    assert "node 'Vertices': its compressed array cannot be read" in str(e.value)


ASCII = """; FBX 7.4.0 project file
; a comment line
FBXHeaderExtension:  {
\tFBXVersion: 7400
}
Objects:  {
\tModel: 12345, "Model::Hips", "LimbNode" {
\t\tVersion: 232
\t\tProperties70:  {
\t\t\tP: "Lcl Translation", "Lcl Translation", "", "A",1.5,2,-3.25
\t\t\tP: "Weird", "double", "Number", "",1.#INF, -1.#IND
\t\t}
\t\tShading: T
\t}
\tGeometry: 7, "Geometry::Body", "Mesh" {
\t\tVertices: *9 {
\t\t\ta: 0,0.25,0.5,0.75,1,
1.25,1.5,1.75,2
\t\t}
\t\tPolygonVertexIndex: *3 {
\t\t\ta: 0,1,-3
\t\t}
\t}
}
Connections:  {
\t;Model::Body, Model::Hips
\tC: "OO",7,12345
}
"""


def test_an_ascii_file_reads_into_the_same_tree(tmp_path):
    path = tmp_path / "scene.fbx"
    path.write_text(ASCII)
    doc = read_fbx_document(path)
    assert (doc.binary, doc.version) == (False, 7400)
    model = doc.node("Objects").child("Model")
    assert model.props == [12345, "Model::Hips", "LimbNode"] and model.where == 7
    props = model.child("Properties70").children_named("P")
    assert props[0].props[4:] == [1.5, 2, -3.25]
    assert props[1].props[4] == float("inf") and np.isnan(props[1].props[5])
    assert model.child("Shading").props == ["T"]
    geom = doc.node("Objects").child("Geometry")
    np.testing.assert_array_equal(geom.child("Vertices").props[0], np.arange(9) / 4)
    assert geom.child("PolygonVertexIndex").props[0].dtype == np.int64
    assert doc.node("Connections").child("C").props == ["OO", 7, 12345]


@pytest.mark.parametrize("text,line,words", [
    (ASCII.replace("*9 {", "*10 {"), 16, "array 'Vertices' states 10 values and holds 9"),
    (ASCII[:ASCII.index("Connections") - 2], 6, "node 'Objects' opened here is never closed"),
    ("Objects:  {\n}\n}\n", 3, "'}' closes no node"),
    ("Objects: @12\n", 1, "unexpected '@12'"),
])
def test_a_broken_ascii_file_names_its_line(tmp_path, text, line, words):
    path = tmp_path / "bad.fbx"
    path.write_text(text)
    with pytest.raises(ParseError) as e:
        read_fbx_document(path)
    assert str(e.value).startswith(f"{path}:{line}: {words}"), str(e.value)


# --- Blender's own exporter -------------------------------------------------------------------

BLENDER_EXPORT = r"""
import sys, bpy
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.object.armature_add()
arm = bpy.context.active_object
arm.name = "rig"
bpy.ops.object.mode_set(mode="EDIT")
b = arm.data.edit_bones.new("shin")
b.head, b.tail, b.parent = (0, 0, 1), (0, 0, 0.1), arm.data.edit_bones["Bone"]
bpy.ops.object.mode_set(mode="POSE")
for f, angle in ((1, 0.0), (10, 0.5), (20, 1.0)):
    arm.pose.bones["shin"].rotation_mode = "XYZ"
    arm.pose.bones["shin"].rotation_euler = (angle, 0, 0)
    arm.pose.bones["shin"].keyframe_insert("rotation_euler", frame=f)
bpy.ops.object.mode_set(mode="OBJECT")
bpy.context.scene.frame_end = 20
bpy.ops.export_scene.fbx(filepath=sys.argv[-1], use_selection=False, add_leaf_bones=False,
                         bake_anim=True)
"""


@pytest.mark.blender
def test_blenders_own_fbx_export_reads(tmp_path):
    from test_blender import run_blender_script
    out = tmp_path / "rig.fbx"
    run_blender_script(BLENDER_EXPORT, [out], tmp_path)
    doc = read_fbx_document(out)
    assert doc.binary and doc.version == 7400
    objects = doc.node("Objects")
    limbs = [m.props[1] for m in objects.children_named("Model") if m.props[2] == "LimbNode"]
    assert sorted(limbs) == ["Model::Bone", "Model::shin"]
    curves = objects.children_named("AnimationCurve")
    assert curves and all(isinstance(c.child("KeyTime").props[0], np.ndarray) for c in curves)
    assert doc.node("GlobalSettings") is not None


# --- the ufbx corpus ---------------------------------------------------------------------------

def test_every_real_file_of_the_ufbx_corpus_reads_and_its_broken_ones_say_where(ufbx_files):
    """Files from Maya, 3ds Max, MotionBuilder, Blender and others, 6100-7700, ASCII and
    binary: every one reads, but those ufbx itself expects to fail (``_fail``); those, and
    749 fuzzed files, fail with a ParseError, never anything else."""
    real = [f for f in ufbx_files if not f.name.startswith("fuzz")]
    assert len(real) > 600
    refused = []
    for f in real:
        try:
            read_fbx_document(f)
        except ParseError as e:
            refused.append(f.name)
            assert str(e).startswith(str(f))
    assert refused and all("_fail" in name for name in refused), refused
    for f in ufbx_files:
        if f.name.startswith("fuzz"):
            try:
                read_fbx_document(f)
            except ParseError:
                pass


def test_ascii_and_binary_exports_of_one_scene_hold_the_same_tree(ufbx_files):
    by_name = {f.name: f for f in ufbx_files}
    pairs = [(by_name[n], by_name[n.replace("_ascii", "_binary")]) for n in by_name
             if n.endswith("_ascii.fbx") and n.replace("_ascii", "_binary") in by_name]
    assert len(pairs) > 100
    for a, b in pairs[:60]:
        ta, tb = read_fbx_document(a), read_fbx_document(b)
        oa, ob = ta.node("Objects"), tb.node("Objects")
        if oa is None or ob is None:
            continue
        assert [c.name for c in oa.children] == [c.name for c in ob.children], a.name
        for ca, cb in zip(oa.children, ob.children):
            va, vb = ca.child("Vertices"), cb.child("Vertices")
            if va is not None and vb is not None and len(va.props) == len(vb.props) == 1 \
                    and isinstance(va.props[0], np.ndarray):
                np.testing.assert_allclose(va.props[0], vb.props[0], rtol=1e-5, atol=1e-5,
                                           err_msg=a.name)
