"""layering: how each USD value type resamples and is stored, and layer records."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf

from mocap2usd.errors import ConversionError
from mocap2usd.layering import _numpy_dtype, converter, layer_record, sample_kind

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


@pytest.mark.parametrize("scalar,dtype", [
    ("float3", np.float32), ("quatf", np.float32), ("double", np.float64),
    ("matrix4d", np.float64), ("half3", np.float16), ("quath", np.float16),
    ("int2", np.int32), ("uint", np.uint32), ("point3f", np.float32),
    ("normal3d", np.float64), ("color3h", np.float16), ("timecode", np.float64),
])
def test_each_scalar_type_has_its_numpy_dtype(scalar, dtype):
    assert _numpy_dtype(scalar) is dtype


def test_converters_give_the_values_usd_stores():
    q = converter(T.QuatfArray)(np.array([[0.0, 0.0, 0.0, 1.0]]))
    assert list(q)[0].GetReal() == 1.0
    assert converter(T.Double)(np.array(2.5)) == 2.5
    assert converter(T.Bool)(np.array(True)) is True
    assert converter(T.Token)(np.array("a")) == "a"
    assert converter(T.Float3)(np.array([1.0, 2.0, 3.0])) == (1.0, 2.0, 3.0)


def test_layer_records_say_what_is_wrong(tmp_path):
    with pytest.raises(FileNotFoundError):
        layer_record(tmp_path / "none.usda", "retime")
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
