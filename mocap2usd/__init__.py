"""mocap2usd: Acclaim ASF/AMC motion capture to OpenUSD UsdSkel takes, and retimed layers.

Public API::

    skel = mocap2usd.read_asf("07.asf")            # Skeleton, angles in radians
    motion = mocap2usd.read_amc("07_05.amc", skel)  # Motion: (frames, channels) arrays
    result = mocap2usd.convert("07.asf", "07_05.amc", "07_05.usdc")   # ConvertResult
    findings = mocap2usd.validate_file("07_05.usdc")
"""

__version__ = "0.1.0"

from .amc import read_amc
from .asf import read_asf
from .errors import ConversionError, ParseError, UsageError
from .kinematics import forward_kinematics
from .model import Bone, Motion, Skeleton
from .convert import ConvertResult, convert
from .batch import BatchReport, batch
from .retime import RetimeResult, retime
from .validate import validate_file, validate_stage

__all__ = ["read_asf", "read_amc", "forward_kinematics", "convert", "ConvertResult",
           "retime", "RetimeResult", "batch", "BatchReport", "validate_file", "validate_stage",
           "ParseError", "ConversionError", "UsageError", "Skeleton", "Motion", "Bone",
           "__version__"]
