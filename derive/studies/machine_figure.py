"""A 3-D drawing of the whole machine at one pose, from the generated Python kernels: the base and
platform triangles, the three legs, the radial link from O_0 to O_3, the wrist (its centre and
each axis as it lies at that pose) and the tool (to the tool point, with the tool frame); a tool
path, when given, as a curve through the tool points.

Drawn by ``python -m derive simulate --tool-path FILE.csv --machine-plot FILE.png`` at the
path's first row (docs/machine.png is that command's output for the shipped three-axis wrist;
see docs/machine.md).  matplotlib Agg, fixed size and dpi, no timestamp: byte-stable for the
pinned matplotlib and pillow.
"""

from __future__ import annotations

import io

import numpy as np

from .. import output
from ..geometry import wrist_centre

PNG_SOFTWARE = f"{output.MARKER} simulate --machine-plot"
AXIS_LENGTH = 200.0  # mm: how long each wrist axis and tool-frame axis is drawn


def _ours(data: bytes) -> bool:
    return PNG_SOFTWARE.encode() in data[:4096]


def geometry_of_pose(kern, geo, joints) -> dict:
    """The points and directions to draw, from the generated kernels: the platform position by
    dk_newton on the legs, R by rotation(x_of_p(p)), the tool pose by tool_pose and the wrist axes
    (omega_j) from tool_jacobian's wrist columns."""
    joints = np.asarray(joints, dtype=float)
    p, _, status = kern.dk_newton(joints[:3], return_status=True)
    if int(status) not in (0, 1):
        raise ValueError(f"dk_newton found no platform pose for the legs {joints[:3]} (status {int(status)})")
    R = kern.rotation(kern.x_of_p(p))
    theta = joints[3:]
    T = kern.tool_pose(p, theta)
    J = kern.tool_jacobian(p, theta)
    omegas = J[3:, 3:].T  # column j: omega_j in frame 0
    a = np.array(geo.base_points, dtype=float)
    b = p + np.array(geo.platform_points, dtype=float) @ R.T
    W = p + R[:, 2] * wrist_centre(geo.wrist)[0]  # the wrist centre (0, 0, h) of frame 3
    return {"p": p, "R": R, "a": a, "b": b, "W": W, "P": T[:3], "R_tool": T[3:].reshape(3, 3), "omegas": omegas}


def draw(kern, geo, joints, path_points=None, title: str | None = None) -> bytes:
    """The PNG of the machine at ``joints`` (and the tool path's points, (n, 3) mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = geometry_of_pose(kern, geo, joints)
    fig = plt.figure(figsize=(7.0, 7.0), dpi=100)
    ax = fig.add_subplot(projection="3d")
    tri = lambda pts: np.vstack([pts, pts[:1]])  # noqa: E731
    ax.plot(*tri(g["a"]).T, color="0.3", lw=2.0, label="base (Cardan joints)")
    ax.plot(*tri(g["b"]).T, color="tab:blue", lw=2.0, label="mobile platform (spherical joints)")
    for i in range(3):
        ax.plot(*np.stack([g["a"][i], g["b"][i]]).T, color="tab:orange", lw=3.0, label="legs" if i == 0 else None)
    ax.plot(*np.stack([np.zeros(3), g["p"]]).T, color="tab:green", lw=1.5, ls="--", label="radial link O_0 to O_3")
    ax.plot(*np.stack([g["p"], g["W"]]).T, color="tab:purple", lw=3.0, label="wrist (O_3 to its centre W)")
    for j, om in enumerate(g["omegas"]):
        ends = np.stack([g["W"] - 0.5 * AXIS_LENGTH * om, g["W"] + 0.5 * AXIS_LENGTH * om])
        ax.plot(*ends.T, color="violet", lw=1.5, label="wrist axes (at this pose)" if j == 0 else None)
    ax.plot(*np.stack([g["W"], g["P"]]).T, color="tab:red", lw=3.0, label="tool (W to the tool point)")
    for k, c in enumerate(("r", "g", "b")):
        ax.plot(*np.stack([g["P"], g["P"] + AXIS_LENGTH * g["R_tool"][:, k]]).T, color=c, lw=1.0)
    if path_points is not None:
        ax.plot(*np.asarray(path_points).T, color="k", lw=0.8, label="tool path")
    pts = np.vstack(
        [g["a"], g["b"], g["P"], g["W"], np.zeros((1, 3))]
        + ([np.asarray(path_points)] if path_points is not None else [])
    )
    centre, span = (pts.max(0) + pts.min(0)) / 2, float(np.max(pts.max(0) - pts.min(0))) / 2 + 50.0
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - span, c + span)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.view_init(elev=18, azim=-60)
    ax.legend(loc="upper left", fontsize=7)
    deg = ", ".join(f"{np.degrees(v):.1f}" for v in np.asarray(joints)[3:])
    ax.set_title(
        title or f"'{geo.name}': q = {np.round(np.asarray(joints)[:3], 1).tolist()} mm, theta = [{deg}] deg", fontsize=9
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": PNG_SOFTWARE})
    plt.close(fig)
    return buf.getvalue()


def check(path) -> None:
    output.check_file(path, "--machine-plot", _ours)


def write(path, data: bytes) -> None:
    output.write_file(path, data, "--machine-plot", _ours)
