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
    translation) plus a ``<bone>_end`` tip joint per leaf bone with a length. A joint's frame
    is the bone's ASF axis frame ``W_b = G_b · C_b``, so its local rotation is
    ``C_parent⁻¹ · C_b · M_b``, the captured dofs in the bone's own axes. ``jointNames``
    keeps the ASF names; joint paths are valid USD identifiers.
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
