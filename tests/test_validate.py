"""validate: a good take passes; each deliberate break is caught by name."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from pxr import Sdf, Vt

from mocap2usd.cli import main
from mocap2usd.commands.convert import convert
from mocap2usd.usd.validate import validate_file

from conftest import module_scope, PAIRS, SAMPLE_AMC, SAMPLE_ASF, data_path, shared


@pytest.fixture(scope=module_scope, params=["walk-sample", "09_06-run"])
def good(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("good") / "take.usda"
    if request.param == "walk-sample":
        convert(SAMPLE_ASF, SAMPLE_AMC, out)
    else:
        convert(*shared("09_06-run"), out)
    return out


@pytest.mark.parametrize("asf,amc,frames", PAIRS, ids=[p[1].split("/")[1][:-4] for p in PAIRS])
def test_every_shared_take_validates(tmp_path, asf, amc, frames):
    out = tmp_path / "t.usdc"
    convert(data_path(asf), data_path(amc), out, validate=False)
    findings = validate_file(out)
    assert not [f for f in findings if f.is_error], [str(f) for f in findings]


def _broken(good, tmp_path, edit):
    path = tmp_path / "broken.usda"
    shutil.copy(good, path)
    layer = Sdf.Layer.FindOrOpen(str(path))
    edit(layer)
    layer.Save()
    Sdf.Layer.Find(str(path)).Reload()
    return path


def _prim(layer, kind) -> str:
    """Path of the take's Skeleton or Animation prim (named after the take)."""
    return f"/{layer.defaultPrim}/{layer.defaultPrim}_{kind}"


def _wrong_length(layer):
    spec = layer.GetAttributeAtPath(_prim(layer, "Skeleton") + ".restTransforms")
    spec.default = Vt.Matrix4dArray(list(spec.default)[:-1])


def _non_unit(layer):
    path = Sdf.Path(_prim(layer, "Animation") + ".rotations")
    q = np.array(layer.QueryTimeSample(path, 20))
    q[3] *= 1.5
    layer.SetTimeSample(path, 20, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))


def _sign_flip(layer):
    path = Sdf.Path(_prim(layer, "Animation") + ".rotations")
    q = np.array(layer.QueryTimeSample(path, 20))
    q[5] *= -1
    layer.SetTimeSample(path, 20, Vt.QuatfArray.FromNumpy(q.astype(np.float32)))


def _missing_scales(layer):
    prim = layer.GetPrimAtPath(_prim(layer, "Animation"))
    prim.RemoveProperty(prim.properties["scales"])


def _misordered(layer):
    for prim in ("Skeleton", "Animation"):
        spec = layer.GetAttributeAtPath(f"{_prim(layer, prim)}.joints")
        joints = list(spec.default)
        joints[1], joints[2] = joints[2], joints[1]     # lhipjoint/lfemur: child first
        spec.default = Vt.TokenArray(joints)


def _bad_token(layer):
    for prim in ("Skeleton", "Animation"):
        spec = layer.GetAttributeAtPath(f"{_prim(layer, prim)}.joints")
        joints = list(spec.default)
        joints[1] = "root/l-hip"
        spec.default = Vt.TokenArray(joints)


def _bad_bind(layer):
    spec = layer.GetAttributeAtPath(_prim(layer, "Skeleton") + ".bindTransforms")
    m = np.array(spec.default)
    m[4, 3, 0] += 5.0
    spec.default = Vt.Matrix4dArray.FromNumpy(m)


def _short_late_sample(layer):
    """The translations of one late sample lose a joint (the first samples are fine)."""
    path = Sdf.Path(_prim(layer, "Animation") + ".translations")
    times = layer.ListTimeSamplesForPath(path)
    t = times[len(times) - 2]
    v = np.array(layer.QueryTimeSample(path, t))[:-1]
    layer.SetTimeSample(path, t, Vt.Vec3fArray.FromNumpy(v.astype(np.float32)))


def _duplicate_joint(layer):
    for prim in ("Skeleton", "Animation"):
        spec = layer.GetAttributeAtPath(f"{_prim(layer, prim)}.joints")
        joints = list(spec.default)
        joints[2] = joints[1]                 # lhipjoint listed twice, lfemur gone
        spec.default = Vt.TokenArray(joints)


def _bind_rotated(layer):
    """One bind transform turned 10 degrees, its translation untouched."""
    spec = layer.GetAttributeAtPath(_prim(layer, "Skeleton") + ".bindTransforms")
    m = np.array(spec.default)
    c, s_ = np.cos(np.radians(10)), np.sin(np.radians(10))
    m[4, :3, :3] = m[4, :3, :3] @ np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    spec.default = Vt.Matrix4dArray.FromNumpy(m)


def _no_metadata(layer):
    layer.pseudoRoot.ClearInfo("metersPerUnit")
    layer.pseudoRoot.ClearInfo("timeCodesPerSecond")


@pytest.mark.parametrize("edit,expected", [
    (_wrong_length, "mocap2usd:ArrayLengths.Length_restTransforms"),
    (_non_unit, "mocap2usd:Quaternions.NonUnitQuaternion"),
    (_sign_flip, "mocap2usd:Quaternions.SignFlip"),
    (_missing_scales, "mocap2usd:ArrayLengths.Missing_scales"),
    (_misordered, "mocap2usd:JointOrder.ParentNotBeforeChild"),
    (_bad_token, "mocap2usd:JointOrder.InvalidJointPath"),
    (_bad_bind, "mocap2usd:BindIsRestComposed.BindNotRestComposed"),
    (_no_metadata, "mocap2usd:StageMetadata.Missing_metersPerUnit"),
    (_short_late_sample, "mocap2usd:ArrayLengths.Length_translations"),
    (_duplicate_joint, "mocap2usd:JointOrder.DuplicateJoint"),
    (_bind_rotated, "mocap2usd:BindIsRestComposed.BindNotRestComposed"),
], ids=lambda v: getattr(v, "__name__", "")[1:] if callable(v) else "")
def test_each_break_is_caught(good, tmp_path, edit, expected, capsys):
    assert not [f for f in validate_file(good) if f.is_error]
    path = _broken(good, tmp_path, edit)
    errors = [f for f in validate_file(path) if f.is_error]
    assert expected in [f.validator for f in errors], [str(f) for f in errors]
    assert main(["validate", str(path)]) == 1
    assert expected in capsys.readouterr().out
