"""mocap2usd: Acclaim ASF/AMC motion capture to OpenUSD UsdSkel takes, and retimed layers.

Public API::

    skel = mocap2usd.read_asf("07.asf")            # Skeleton, angles in radians
    motion = mocap2usd.read_amc("07_05.amc", skel)  # Motion: (frames, channels) arrays
"""

from .amc import read_amc
from .asf import read_asf
from .errors import ConversionError, ParseError
from .kinematics import forward_kinematics
from .model import Bone, Motion, Skeleton

__version__ = "0.1.0"

__all__ = ["read_asf", "read_amc", "forward_kinematics", "ParseError", "ConversionError",
           "Skeleton", "Motion", "Bone", "__version__"]
