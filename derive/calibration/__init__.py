"""Calibration: from laser-tracker measurements to a calibrated geometry file.

``python -m derive calibrate`` (:mod:`derive.commands.calibrate`) in three modes (the option names
are a contract):

* ``--geometry nominal.toml --data measured.csv --out calibrated.toml [--target X,Y,Z]
  [--json PATH] [--report PATH.md] [--truth truth.toml] [--allow-partial]``: identify and solve;
  write the calibrated geometry (explicit points and ``[legs] offset``), and optionally the JSON
  and the Markdown report.  ``--truth`` (synthetic data only) adds the errors against a known
  geometry.  Rows that repeat a pose and fewer than MIN_POSES distinct poses exit 2; data that
  identify fewer combinations than the target can on this geometry exit 1 (one line, nothing
  written) unless ``--allow-partial``.  The numbers written: :mod:`derive.calibration.digits`.
* ``--simulate N --perturb SIGMA_MM --noise SIGMA_MM [--seed K] --out DIR``: synthetic data from a
  randomly perturbed copy of the geometry: ``DIR/truth.toml``, ``DIR/measured.csv`` and our
  ``manifest.json``.
* ``--suggest N``: N poses from a workspace grid that make the identification well conditioned,
  printed as CSV ``x,y,z,q1,q2,q3`` (O_3's position in frame 0 and the encoder readings of the
  nominal geometry there, mm).

The measurement model.  The encoders are precise and the tracker is not: the noise is on the
measured target positions m_k (mm, frame 0).  The residual is therefore the target position's,

    e_k(theta) = m_k - (p_k + R(p_k) t),    p_k(theta) the direct kinematics of the readings q_k,

which is the maximum-likelihood criterion for isotropic Gaussian tracker noise with exact
readings: sum |e_k|^2 is the negative log-likelihood, the residual RMS is in the tracker's units,
and sigma^2 (J^T J)^-1 is the estimate's covariance.  The joint-space alternative,
q_k - q(p(m_k); theta), needs no direct kinematics but puts the tracker's noise through J^-1
(eps_q = J^-1 eps_m): its errors are correlated and of a size that changes over the workspace, so
unweighted least squares is not the maximum-likelihood estimate, and weighting it properly,
with (J^-1 J^-T)^-1, gives the Cartesian residual back to first order.  With an offset target it
also needs p from m (solving m = p + R(p) t) inside the residual.  The direct kinematics per pose
is Newton's method on reading(p; theta) = q_k from the pose of the measured position; its
derivative is the implicit function theorem's (see :mod:`derive.calibration.measurement`).

The calibrated file's ``[legs] offset`` is honoured by every generated kernel: their joint values
are the encoder readings q_i = |d_i| - o_i.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

N_PARAMS = 21
# The fewest distinct poses `calibrate` accepts and `--suggest` proposes (docs/calibration.md
# quotes it): one pose per parameter.  Each leg's seven parameters then meet 21 readings, three
# per parameter, so that the noise is estimated with 3n - k = 45 degrees of freedom (k = 18), and
# every cross-validation fit (four fifths of the poses, at least 16) still holds more than twice
# the seven readings a leg's parameters need.
MIN_POSES = 21
# Two rows whose three encoder readings all agree within this (mm) are one pose measured twice
# (or a copied row): above a linear encoder's resolution and a servo's repeatability at one
# commanded pose, far below the spacing of any useful pose set (the `--suggest` grid's poses lie
# tens of mm apart; two poses SAME_POSE_MM apart have residual Jacobians equal to ~1e-5
# relatively, so the second adds nothing to the identification).  `calibrate` refuses them.
SAME_POSE_MM = 0.01
SIMULATE_FILES = ("truth.toml", "measured.csv")
DEFAULT_SEED = 0


def shown(path) -> str:
    """A path as the files record it: relative to the working folder when below it."""
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def file_sha256(path: Path) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""
