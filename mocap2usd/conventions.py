"""The conventions of mocap2usd, in one place. Every other module points here.

Units
    Inside the pipeline lengths are in **ASF units** (whatever ``:units length`` says; a
    numeric ``L`` means one unit is ``1/L`` inch, so CMU/Vicon's 0.45 is 0.0564444 m).
    A take is written in its output unit (``cm`` by default) and the stage's
    ``metersPerUnit`` says which. BVH, when it lands, has no unit of its own.
Angles
    **Radians** everywhere after reading, whatever the files used (``angle deg``/``rad``,
    ``:DEGREES``/``:RADIANS``).
Vectors and matrices
    **Column vectors** internally: ``v' = R @ v``, ``G_child = G_parent @ L``. Only where a
    Gf matrix is written or read (``restTransforms``, ``bindTransforms``, evaluated joint
    transforms) are matrices **row-vector**: the transpose, translation in row 3, and
    ``world[j] = local[j] @ world[parent]``.
Quaternions
    numpy arrays, ``Vt.QuatfArray.FromNumpy`` and ``np.array(quatfArray)``: **(x, y, z, w)**,
    scalar last (like ``scipy.spatial.transform``). ``Gf.Quatf(w, x, y, z)`` and usda text:
    scalar first. Written rotations are unit length and sign-continuous over time per joint
    (``dot(q[t], q[t-1]) >= 0``).
Arrays
    Public arrays are **batch-first**: ``(F, B, ...)`` for F frames and B bones (or J joints),
    ``(..., 4)`` quaternions, ``(..., 3, 3)`` rotations. Component-first layouts are private
    to the module whose hot loop uses them (kinematics).
Time
    One time code per captured frame: time code = AMC frame number, so
    ``timeCodesPerSecond == framesPerSecond`` = the capture rate (``--fps``, default 120,
    CMU's). Start/end time codes are the first and last frame numbers.
Axes
    ``upAxis = Y``: the ASF world frame (Y up for CMU/Vicon data) is written as it is.
Joints
    One UsdSkel joint per ASF bone at the point it rotates about (the root at the root
    translation) plus a ``<bone>_end`` tip joint per leaf bone with a length, which carries
    its bone's frame. By default (``joint_orient="bone"``) a joint's frame is the bone's ASF
    axis frame ``W_b = G_b · C_b`` turned by a constant ``R_b`` so that +Y runs along the
    bone towards its end, X kept as close as possible to the ASF X (Z to the ASF Z for a bone
    along X); the root and bones of length 0 keep ``W_b``. Local rotations are then
    ``R_parent⁻¹ · C_parent⁻¹ · C_b · M_b · R_b``. With ``joint_orient="asf"``, ``R_b = I``:
    the local rotation is the captured dofs in the bone's own axes. Joint positions are the
    same either way. ``jointNames`` keeps the ASF names; joint paths are valid identifiers.
Prims
    ``/<take>`` (SkelRoot, the defaultPrim) holds ``<take>_Skeleton``, ``<take>_Animation``
    and the figure mesh ``<take>_Figure``: consumers name imported objects after prims.
Acclaim reading
    ``axis a b c ORDER`` rotates about fixed axes in the order of the letters. A bone's AMC
    rotations apply in the order its ``dof`` line lists them (the root's in its ``order``).
"""

__all__ = ["UP_AXIS", "QUAT_LAYOUT", "GF_QUAT_LAYOUT"]

#: The stage up axis every take is written with.
UP_AXIS = "Y"
#: Quaternion component order in numpy and in ``Vt.QuatfArray`` memory.
QUAT_LAYOUT = "xyzw"
#: Quaternion component order of ``Gf.Quatf``/``Gf.Quatd`` constructors and usda text.
GF_QUAT_LAYOUT = "wxyz"
