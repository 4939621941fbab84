"""inspect and preview: facts about what a take holds and what the pictures show."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocap2usd import UsageError
from mocap2usd.cli import main
from mocap2usd.commands.convert import convert
from mocap2usd.commands.inspection import inspect_take
from mocap2usd.commands.retime import retime

from conftest import module_scope, GENERIC_TAKES, take_sources

PIL = pytest.importorskip("PIL.Image", reason="Pillow (with matplotlib) is not installed")
pytest.importorskip("matplotlib", reason="the preview extra is not installed")
from mocap2usd.commands.preview import COLOURS, preview  # noqa: E402


@pytest.fixture(scope=module_scope, params=list(GENERIC_TAKES))
def takes(request, tmp_path_factory):
    d = tmp_path_factory.mktemp("takes")
    take = d / f"{request.param}.usdc"
    convert(*take_sources(request.param), take)
    late = d / "late.usda"
    retime(take, late, keys=[(150, 160)])
    fast = d / "fast.usda"
    retime(take, fast, speed=2, mode="offset")
    clips = d / "clips.usda"
    retime(take, clips, keys=[(150, 160)], mode="clips")
    return take, late, fast, clips


def test_inspect_names_the_layer_that_supplies_the_samples(takes, capsys):
    take, late, fast, clips = takes
    orig = inspect_take(take)
    n = int(orig["end"])
    assert orig["animation_source"]["layer"] == str(take)
    assert (orig["start"], orig["end"], orig["frames"]) == (1, n, n)
    assert n == (240 if take.stem == "walk-sample" else 450)
    assert orig["joints"] == 38 and orig["retime"] is None
    assert orig["figure_height_m"] == pytest.approx(1.6, abs=0.3)
    assert orig["validation"]["errors"] == 0
    warped = inspect_take(late)
    assert warped["animation_source"]["layer"] == str(late)
    assert [e["layer"] for e in warped["layer_stack"]] == [str(late), str(take)]
    assert warped["retime"]["keys"] == [[150.0, 160.0]]
    f = inspect_take(fast)
    assert f["animation_source"]["layer"] == str(take)
    assert f["animation_source"]["layer_offset"]["scale"] == pytest.approx(0.5)
    assert (f["start"], f["end"]) == (1, (n + 2) // 2)       # rounded up: the last pose
    c = inspect_take(clips)
    assert c["animation_source"]["kind"] == "value clips"
    assert c["animation_source"]["clip_assets"] == [str(take)]
    assert main(["inspect", str(late), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["retime"]["mode"] == "bake" and out["end"] == n
    assert main(["inspect", str(late)]) == 0
    text = capsys.readouterr().out
    assert "animation samples: time samples in late.usda" in text and "retime:" in text


def _pixels_near(img, hex_colour, tol=40):
    rgb = np.asarray(img.convert("RGB")).astype(int)
    c = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return np.abs(rgb - c).max(axis=-1) <= tol


def test_contact_sheet_size_frames_and_figure_inside(takes, tmp_path):
    take = takes[0]
    out = tmp_path / "sheet.png"
    r = preview(take, out, frames=[1, 100, 200], size=(900, 400), view="persp")
    assert r.frames == [1, 100, 200]
    img = PIL.open(out)
    assert img.size == (900, 400)
    fig = _pixels_near(img, COLOURS["figure"])
    assert fig.sum() > 500
    ys, xs = np.nonzero(fig)
    assert xs.min() > 2 and ys.min() > 2 and xs.max() < 897 and ys.max() < 397
    assert _pixels_near(img, COLOURS["compare"]).sum() == 0
    assert _pixels_near(img, COLOURS["trail"]).sum() == 0


def test_compare_colour_appears_only_with_compare(takes, tmp_path):
    take, fast = takes[0], takes[2]      # at frame 100 the fast take shows frame 199
    with_cmp = tmp_path / "cmp.png"
    preview(take, with_cmp, frames=[100], compare=fast)
    assert _pixels_near(PIL.open(with_cmp), COLOURS["compare"]).sum() > 200
    trail = tmp_path / "trail.png"
    preview(take, trail, frames=[150], trail="rhand", view="side")
    img = PIL.open(trail)
    assert _pixels_near(img, COLOURS["trail"]).sum() > 100
    assert _pixels_near(img, COLOURS["compare"]).sum() == 0


def test_gif_has_one_frame_per_requested_frame(takes, tmp_path):
    take = takes[0]
    out = tmp_path / "a.gif"
    r = preview(take, out, range=(100, 139), fps=30, view="side")
    img = PIL.open(out)
    assert img.n_frames == 40 == len(r.frames)
    assert img.size == (480, 480)
    assert img.info["duration"] == 30        # GIF delays are whole hundredths of a second
    stepped = tmp_path / "b.gif"
    assert main(["preview", str(take), "-o", str(stepped), "--range", "1:100", "--step", "3"]) == 0
    assert PIL.open(stepped).n_frames == 34


def test_preview_draws_what_usd_evaluates(takes, tmp_path):
    """A retime layer is drawn from its own samples: at frame 160 the warped figure is the
    original's frame 150, so the two sheets are pixel-identical."""
    take, late = takes[0], takes[1]
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    preview(take, a, frames=[150], trail=None)
    preview(late, b, frames=[160])
    pa, pb = np.asarray(PIL.open(a)), np.asarray(PIL.open(b))
    fa, fb = _pixels_near(PIL.open(a), COLOURS["figure"]), _pixels_near(PIL.open(b),
                                                                          COLOURS["figure"])
    # the legend (top right) names each file; the figures below it are the same pixels
    top = fa.shape[0] // 5
    assert (fa[top:] == fb[top:]).mean() > 0.999
    assert pa.shape == pb.shape


@pytest.mark.parametrize("kwargs,words", [
    (dict(frames=[0]), "outside the take"),
    (dict(trail="tail"), "no such joint"),
    (dict(view="iso"), "view must be"),
    (dict(range=(400, 500)), "outside the take"),
])
def test_preview_refuses_bad_requests(takes, tmp_path, kwargs, words):
    with pytest.raises(UsageError) as e:
        preview(takes[0], tmp_path / "x.png", **kwargs)
    assert words in str(e.value)
    assert not (tmp_path / "x.png").exists()


def test_preview_needs_png_or_gif_and_force(takes, tmp_path, capsys):
    assert main(["preview", str(takes[0]), "-o", str(tmp_path / "x.jpg")]) == 2
    out = tmp_path / "x.png"
    assert main(["preview", str(takes[0]), "-o", str(out)]) == 0
    assert main(["preview", str(takes[0]), "-o", str(out)]) == 2
    assert "--force" in capsys.readouterr().err


def _blue_centres(png, cols, rows):
    """Per panel of a contact sheet, the mean x of the figure's blue pixels, as a fraction
    of the panel's width."""
    from PIL import Image
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    blue = (img[..., 2] > 150) & (img[..., 0] < 80) & (img[..., 1] < 140)
    h, w = blue.shape[0] // rows, blue.shape[1] // cols
    out = []
    for r in range(rows):
        for c in range(cols):
            ys, xs = np.nonzero(blue[r * h:(r + 1) * h, c * w:(c + 1) * w])
            if len(xs):
                out.append(xs.mean() / w)
    return np.array(out)


def test_a_travelling_take_is_followed_in_the_side_view_and_framed_whole_otherwise(
        sample_take, tmp_path):
    pytest.importorskip("matplotlib")
    from mocap2usd.commands.preview import preview
    followed = preview(sample_take, tmp_path / "f.png", view="side")
    whole = preview(sample_take, tmp_path / "w.png", view="side", follow=False)
    top = preview(sample_take, tmp_path / "t.png", view="top")
    assert (followed.follow, whole.follow, top.follow) == (True, False, False)
    f = _blue_centres(tmp_path / "f.png", 3, 3)
    w = _blue_centres(tmp_path / "w.png", 3, 3)
    assert len(f) == len(w) == 8
    # followed: every panel's figure near its middle; whole path: the figure walks across
    assert np.abs(f - 0.5).max() < 0.12
    assert np.ptp(w) > 0.4


def test_every_sheet_and_gif_has_a_legend_naming_what_is_drawn(sample_take, tmp_path,
                                                               monkeypatch):
    pytest.importorskip("matplotlib")
    from matplotlib.axes import Axes

    from mocap2usd.commands.edit import edit
    from mocap2usd.commands.preview import preview
    labels = []
    real = Axes.legend

    def spy(self, *args, handles=None, **kwargs):
        labels.append([h.get_label() for h in handles])
        return real(self, *args, handles=handles, **kwargs)
    monkeypatch.setattr(Axes, "legend", spy)
    preview(sample_take, tmp_path / "a.png", frames=[1, 50, 100])
    assert labels == [[sample_take.name]]                    # on the first panel only
    labels.clear()
    contacts = tmp_path / "c.usdc"
    edit(sample_take, contacts, contacts=True)
    preview(contacts, tmp_path / "b.gif", range=(1, 30), step=10, compare=sample_take,
            trail="rhand")
    assert labels == [["c.usdc", sample_take.name, "path of rhand", "foot on the ground"]]
