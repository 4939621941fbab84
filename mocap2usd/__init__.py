"""mocap2usd: Acclaim ASF/AMC and BVH motion capture to OpenUSD UsdSkel takes, and retimed and
edited layers over them.

Public API (the conventions are in :mod:`mocap2usd.conventions`)::

    skel = mocap2usd.read_asf("07.asf")            # Skeleton, angles in radians
    motion = mocap2usd.read_amc("07_05.amc", skel)  # Motion: (frames, channels) arrays
    pose = mocap2usd.forward_kinematics(motion)     # Pose: (F, B, 3) starts/ends, ...
    result = mocap2usd.convert("07.asf", "07_05.amc", "07_05.usdc")   # ConvertResult
    findings = mocap2usd.validate_file("07_05.usdc")

Each name is imported on first use (a command imports only the modules it needs, so
``mocap2usd convert`` does not pay for batch, edit or retarget).
"""

import importlib
import sys
import types

from ._version import __version__

#: public name -> the module that defines it
_WHERE = {
    "read_asf": "asf", "read_amc": "amc", "read_bvh": "bvh",
    "batch": "batch", "BatchReport": "batch",
    "convert": "convert", "ConvertResult": "convert",
    "edit": "edit", "EditResult": "edit",
    "ConversionError": "errors", "ParseError": "errors", "UsageError": "errors",
    "export_bvh": "export", "export_amc": "export", "ExportResult": "export",
    "inspect_take": "inspection",
    "forward_kinematics": "kinematics", "Pose": "kinematics",
    "Bone": "model", "Motion": "model", "Skeleton": "model",
    "ConvertOptions": "options",
    "preview": "preview", "PreviewResult": "preview",
    "retarget": "retarget", "RetargetResult": "retarget",
    "retime": "retime", "RetimeResult": "retime",
    "Finding": "validate", "validate_file": "validate", "validate_stage": "validate",
}

__all__ = ["read_asf", "read_amc", "forward_kinematics", "Pose", "convert", "ConvertOptions",
           "ConvertResult", "retime", "RetimeResult", "batch", "BatchReport", "inspect_take",
           "preview", "PreviewResult", "validate_file", "validate_stage", "Finding",
           "export_bvh", "export_amc", "ExportResult", "read_bvh", "edit", "EditResult",
           "retarget", "RetargetResult",
           "ParseError", "ConversionError", "UsageError", "Skeleton", "Motion", "Bone",
           "__version__"]


def __getattr__(name):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'mocap2usd' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """Importing a submodule sets it as an attribute of its package. Where a public
    function has its module's name (``convert``, ``batch``, ``edit``, ``retime``,
    ``retarget``, ``preview``), the attribute stays the function, as it would be had the
    package imported everything up front."""

    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and _WHERE.get(name) == name:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
