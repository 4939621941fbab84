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

from ._version import __version__

#: public name -> the module that defines it
_WHERE = {
    "read_asf": "read.asf", "read_amc": "read.amc", "read_bvh": "read.bvh",
    "batch": "commands.batch", "BatchReport": "commands.batch",
    "convert": "commands.convert", "ConvertResult": "commands.convert",
    "edit": "commands.edit", "EditResult": "commands.edit",
    "ConversionError": "errors", "ParseError": "errors", "UsageError": "errors",
    "export_bvh": "commands.export", "export_amc": "commands.export", "ExportResult": "commands.export",
    "inspect_take": "commands.inspection",
    "forward_kinematics": "motion.kinematics", "Pose": "motion.kinematics",
    "Bone": "read.model", "Motion": "read.model", "Skeleton": "read.model",
    "ConvertOptions": "options",
    "preview": "commands.preview", "PreviewResult": "commands.preview",
    "retarget": "commands.retarget", "RetargetResult": "commands.retarget",
    "retime": "commands.retime", "RetimeResult": "commands.retime",
    "Finding": "usd.validate", "validate_file": "usd.validate", "validate_stage": "usd.validate",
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

