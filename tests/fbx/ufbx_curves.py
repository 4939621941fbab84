"""Every animation curve of FBX files as the ufbx library evaluates it (its Python bindings),
printed as JSON: the tests' independent judge of key interpolation and tangents.

    python3 tests/fbx/ufbx_curves.py FILE [FILE ...]

prints {file: [{"times": [key seconds], "values": [key values], "at": [seconds],
"want": [values]} per curve]}, ``at`` a grid over the keys (each span's quarter points,
or 200 instants when the curve has more than 50 keys); a file ufbx refuses maps to null.
Run in a process of its own: the bindings (0.0.5) crash when a scene is freed, so nothing
is freed here (the process ends instead).
"""

import json
import os
import sys

import numpy as np
import ufbx

from ufbx_reference import KEEP, items     # (its import disables the garbage collector)


def curves_of(path):
    try:
        scene = ufbx.load_file(path)
    except Exception:                          # a file ufbx itself refuses
        return None
    KEEP.append(scene)
    out = []
    for curve in items(scene.anim_curves):
        key = items(curve.keyframes)
        if len(key) < 2:
            continue
        times = np.array([k.time for k in key])
        if len(key) > 50:
            at = np.linspace(times[0], times[-1], 200)
        else:
            at = (times[:-1, None] + np.diff(times)[:, None] * np.array([0.25, 0.5, 0.75])
                  ).ravel()
        out.append({"times": times.tolist(), "values": [k.value for k in key],
                    "at": at.tolist(), "want": [curve.evaluate(float(t), 0.0) for t in at]})
    return out


if __name__ == "__main__":
    json.dump({path: curves_of(path) for path in sys.argv[1:]}, sys.stdout)
    sys.stdout.flush()
    os._exit(0)                    # no teardown: the bindings crash freeing their objects
