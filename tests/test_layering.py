"""layering: how each USD value type resamples and is stored, and layer records."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from pxr import Gf, Sdf

from mocap2usd.errors import ConversionError, UsageError
from mocap2usd.usd.layering import (check_layer_target, converter, create_layer, derived_provenance,
                               layer_record, sample_kind, write_samples)
from mocap2usd.usd.stage import open_stage

T = Sdf.ValueTypeNames


@pytest.mark.parametrize("type_name,kind", [
    (T.QuatfArray, "quat"), (T.Quatd, "quat"), (T.Quath, "quat"),
    (T.Float3Array, "linear"), (T.Double, "linear"), (T.Half3, "linear"),
    (T.Point3fArray, "linear"), (T.Vector3d, "linear"), (T.Normal3f, "linear"),
    (T.Color3f, "linear"), (T.TexCoord2f, "linear"), (T.Matrix4dArray, "linear"),
    (T.Int, "linear"), (T.Int2Array, "linear"),
    (T.Bool, "held"), (T.BoolArray, "held"), (T.Token, "held"), (T.StringArray, "held"),
    (T.Asset, "held"), (T.UChar, "held"),
])
def test_each_value_type_resamples_as_its_kind(type_name, kind):
    assert sample_kind(type_name) == kind


def test_converters_give_the_values_usd_stores():
    q = converter(T.QuatfArray)(np.array([[0.0, 0.0, 0.0, 1.0]]))
    assert list(q)[0].GetReal() == 1.0
    assert converter(T.Double)(np.array(2.5)) == 2.5
    assert converter(T.Bool)(np.array(True)) is True
    assert converter(T.Token)(np.array("a")) == "a"
    assert converter(T.Float3)(np.array([1.0, 2.0, 3.0])) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize("type_name,values,stored", [
    (T.Int64Array, np.array([2 ** 40, -3]), [2 ** 40, -3]),        # not narrowed to int32
    (T.UInt64Array, np.array([2 ** 63], dtype=np.uint64), [2 ** 63]),
    (T.IntArray, np.array([1.0, -2.0]), [1, -2]),                 # a linear resample's floats
    (T.HalfArray, np.array([0.5, 2.0]), [0.5, 2.0]),
    (T.Matrix4dArray, np.eye(4, dtype=np.float32)[None], [Gf.Matrix4d(1)]),
    (T.TokenArray, np.array(["a", "b"]), ["a", "b"]),              # arrays with no FromNumpy
    (T.StringArray, np.array(["x y"]), ["x y"]),
    (T.AssetArray, np.array([Sdf.AssetPath("./a.usda")], dtype=object),
     [Sdf.AssetPath("./a.usda")]),
])
def test_every_array_type_converts_to_what_usd_stores(type_name, values, stored):
    value = converter(type_name)(values)
    assert type(value) is type_name.type.pythonClass
    assert list(value) == stored


def _take_with_text_samples(sample_take, tmp_path):
    """The sample with time-sampled token[], string[] and int64[] attributes added on its
    root at frames 1..4 (``tag`` = ["f<frame>", "x"], ``note`` = ["n<frame>"], ``count`` =
    [frame * 2**40])."""
    from pxr import Usd, Vt
    src = tmp_path / "tagged.usda"
    assert Sdf.Layer.FindOrOpen(str(sample_take)).Export(str(src))
    stage = Usd.Stage.Open(str(src))
    prim = stage.GetDefaultPrim()
    tag = prim.CreateAttribute("tag", T.TokenArray)
    note = prim.CreateAttribute("note", T.StringArray)
    count = prim.CreateAttribute("count", T.Int64Array)
    for f in range(1, 5):
        tag.Set(Vt.TokenArray([f"f{f}", "x"]), f)
        note.Set(Vt.StringArray([f"n{f}"]), f)
        count.Set(Vt.Int64Array([f * 2 ** 40]), f)
    stage.Save()
    return src, prim.GetPath()


def test_a_bake_carries_token_string_and_int64_array_samples(sample_take, tmp_path):
    from pxr import Usd
    from mocap2usd.commands.retime import retime
    src, path = _take_with_text_samples(sample_take, tmp_path)
    out = tmp_path / "slow.usda"
    retime(src, out, speed=0.5)         # output frame 1 + 2k shows source frame 1 + k
    layer = Sdf.Layer.FindOrOpen(str(out))
    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath(path)
    for frame, source in ((1, 1), (2, 1), (3, 2), (4, 2), (7, 4)):
        # held: between two source samples the earlier one shows
        assert list(layer.QueryTimeSample(path.AppendProperty("tag"), frame)) == \
            [f"f{source}", "x"]
        assert list(prim.GetAttribute("note").Get(frame)) == [f"n{source}"]
        # int64 is linear: source time 1 + (frame - 1) / 2, exact in 2**40 steps, unnarrowed
        assert list(prim.GetAttribute("count").Get(frame)) == [(frame + 1) * 2 ** 39]


def test_a_layer_over_a_take_cannot_be_a_usdz(sample_take, tmp_path):
    stage = open_stage(sample_take)
    for what, article in (("retime", "a"), ("edit", "an"), ("retarget", "a")):
        out = tmp_path / f"{what}.usdz"
        with pytest.raises(UsageError) as e:
            check_layer_target(sample_take, out, stage, what, force=True)
        assert str(e.value) == (
            f"{out}: {article} {what} layer refers to its source by a relative path, which a "
            f".usdz package cannot carry; write .usda, .usdc or .usd")
        out = tmp_path / f"{what}.USDZ"              # the extension in any case
        with pytest.raises(UsageError, match="a .usdz package cannot carry"):
            check_layer_target(sample_take, out, stage, what, force=True)


def test_a_layer_never_writes_over_its_sources_even_with_force(sample_take, tmp_path):
    stage = open_stage(sample_take)
    other = tmp_path / "other.usda"
    Sdf.Layer.CreateNew(str(other)).Save()
    for out, source in ((sample_take, sample_take), (other, other)):
        with pytest.raises(UsageError) as e:
            check_layer_target(sample_take, out, stage, "edit", force=True,
                               inputs=[(other, open_stage(other))])
        assert str(e.value) == (f"{out}: refusing to write over the source {source} or a "
                                f"layer of its stack (even with force=True)")
    existing = tmp_path / "old.usda"
    existing.write_text("#usda 1.0\n")
    with pytest.raises(UsageError) as e:
        check_layer_target(sample_take, existing, stage, "edit", force=False)
    assert str(e.value) == f"{existing}: already exists (use force=True to overwrite)"
    check_layer_target(sample_take, existing, stage, "edit", force=True)


def test_a_new_record_moves_the_sources_record_to_previous():
    from pxr import Usd
    stage = Usd.Stage.CreateInMemory()
    stage.GetRootLayer().customLayerData = {"mocap2usd": {
        "version": "1", "retime": {"source": "./a.usdc", "mode": "bake"}}}
    record = {"source": "./b.usda"}
    assert derived_provenance(stage, "edit", record) == {
        "version": "1",
        "edit": {"source": "./b.usda", "operation": "edit",
                 "previous": {"source": "./a.usdc", "mode": "bake", "operation": "retime"}}}
    # an operation the source's record names already is kept
    stage.GetRootLayer().customLayerData = {"mocap2usd": {
        "edit": {"source": "./c.usda", "operation": "mirror"}}}
    assert derived_provenance(stage, "retarget", {}) == {
        "retarget": {"operation": "retarget",
                     "previous": {"source": "./c.usda", "operation": "mirror"}}}
    # a plain conversion has no previous record
    stage.GetRootLayer().customLayerData = {"mocap2usd": {"version": "1"}}
    assert derived_provenance(stage, "retime", {}) == {
        "version": "1", "retime": {"operation": "retime"}}


def test_a_new_layer_sublayers_its_source_in_the_outputs_format(tmp_path):
    for ext, head in ((".usda", b"#usda 1.0"), (".usdc", b"PXR-USDC"), (".usd", b"PXR-USDC")):
        tmp = tmp_path / f".new.tmp{ext}"
        layer = create_layer(tmp, tmp_path / f"new{ext}", "./take.usdc")
        assert list(layer.subLayerPaths) == ["./take.usdc"]
        assert layer.Save()
        assert tmp.read_bytes().startswith(head), ext


def test_a_usd_layer_is_crate_even_where_usd_defaults_to_text(tmp_path):
    """USD_DEFAULT_FILE_FORMAT=usda makes USD write a plain .usd as text; our .usd is crate
    (the format options name it). USD reads the setting once per process."""
    from mocap2usd.usd.layering import create_layer as in_this_process
    in_this_process(tmp_path / ".here.tmp.usd", tmp_path / "here.usd", "./t.usdc").Save()
    tmp = tmp_path / ".new.tmp.usd"
    code = ("import sys; from mocap2usd.usd.layering import create_layer; "
            "create_layer(sys.argv[1], sys.argv[2], './t.usdc').Save()")
    env = dict(os.environ, USD_DEFAULT_FILE_FORMAT="usda")
    subprocess.run([sys.executable, "-c", code, str(tmp), str(tmp_path / "new.usd")],
                   env=env, check=True, capture_output=True)
    assert tmp.read_bytes().startswith(b"PXR-USDC")


def test_a_layer_that_cannot_be_created_says_why(tmp_path):
    tmp = tmp_path / ".new.tmp.usda"
    held = Sdf.Layer.CreateNew(str(tmp))        # a layer of that name is open already
    out = tmp_path / "new.usda"
    with pytest.raises(ConversionError) as e:
        create_layer(tmp, out, "./take.usdc")
    assert str(e.value) == (f"{out}: could not create a layer there: A layer already exists "
                            f"with identifier '{tmp}'")
    del held


def test_samples_are_written_with_the_variability_asked_for(tmp_path):
    layer = Sdf.Layer.CreateAnonymous()
    write_samples(layer, [("/A", "u", T.Double, Sdf.VariabilityUniform, np.array([1.0, 2.0])),
                          ("/A", "v", T.Double, Sdf.VariabilityVarying, np.array([3.0, 4.0]))],
                  [1, 2.5])
    u, v = (layer.GetAttributeAtPath(f"/A.{n}") for n in "uv")
    assert (u.variability, v.variability) == (Sdf.VariabilityUniform, Sdf.VariabilityVarying)
    assert [layer.QueryTimeSample(v.path, t) for t in (1.0, 2.5)] == [3.0, 4.0]
    assert layer.GetPrimAtPath("/A").specifier == Sdf.SpecifierOver


def test_layer_records_say_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError) as e:
        layer_record(tmp_path / "none.usda", "retime")
    assert (e.value.errno, e.value.strerror, e.value.filename) == (
        2, "No such file or directory", str(tmp_path / "none.usda"))
    bad = tmp_path / "bad.usda"
    bad.write_text("not usd at all")
    with pytest.raises(ConversionError) as e:
        layer_record(bad, "retime")
    assert str(e.value) == f"{bad}: cannot be opened as USD"
    plain = tmp_path / "plain.usda"
    Sdf.Layer.CreateNew(str(plain)).Save()
    for kind, article in (("retime", "a"), ("edit", "an")):
        with pytest.raises(ConversionError) as e:
            layer_record(plain, kind)
        assert str(e.value) == f"{plain}: is not {article} {kind} layer (it records no {kind})"
    made = tmp_path / "made.usda"
    layer = Sdf.Layer.CreateNew(str(made))
    layer.customLayerData = {"mocap2usd": {"edit": {"source": "./t.usdc", "mode": "bake"}}}
    layer.Save()
    assert layer_record(made, "edit") == {"source": "./t.usdc", "mode": "bake"}


def test_joint_names_are_added_only_where_the_skeleton_has_none():
    from pxr import Usd, UsdSkel
    from mocap2usd.usd.layering import add_joint_names
    stage = Usd.Stage.CreateInMemory()
    bare = UsdSkel.Skeleton.Define(stage, "/Bare").GetPrim()
    named = UsdSkel.Skeleton.Define(stage, "/Named")
    named.CreateJointNamesAttr(["mine"])
    layer = Sdf.Layer.CreateAnonymous()
    add_joint_names(layer, bare, ("hips", "leg"))
    add_joint_names(layer, named.GetPrim(), ("other",))
    spec = layer.GetAttributeAtPath("/Bare.jointNames")
    assert (spec.typeName, spec.variability, list(spec.default)) == (
        T.TokenArray, Sdf.VariabilityUniform, ["hips", "leg"])
    assert layer.GetPrimAtPath("/Bare").specifier == Sdf.SpecifierOver
    assert not layer.GetPrimAtPath("/Named")
