"""Makes tests/data/evo/est.txt from gt.txt: the ground truth under a known similarity,
with pose noise, timestamp jitter, dropped poses and poses outside the ground truth's
time range. numpy only; deterministic."""
import numpy as np
from pathlib import Path

here = Path(__file__).parent
gt = np.loadtxt(here / "gt.txt", comments="#")
rng = np.random.default_rng(7)


def quat_to_mat(q):  # x y z w
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat(r):
    w = np.sqrt(max(1e-12, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = (r[2, 1] - r[1, 2]) / (4 * w)
    y = (r[0, 2] - r[2, 0]) / (4 * w)
    z = (r[1, 0] - r[0, 1]) / (4 * w)
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def axis_angle(v):
    th = np.linalg.norm(v)
    if th < 1e-12:
        return np.eye(3)
    k = v / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


align_r = axis_angle(np.array([0.3, -0.7, 0.4]))
align_t = np.array([0.8, -1.5, 2.0])
scale = 0.6
rows = []
for k, row in enumerate(gt):
    if k % 7 == 3:
        continue  # dropped
    t, p, q = row[0], row[1:4], row[4:8]
    r = quat_to_mat(q) @ axis_angle(rng.normal(0, 0.01, 3))
    p = p + rng.normal(0, 0.015, 3) + np.array([0.002 * k, 0, 0])  # noise and drift
    rows.append([t + rng.uniform(-0.004, 0.004), *(scale * align_r @ p + align_t),
                 *mat_to_quat(align_r @ r)])
rows.append([gt[-1, 0] + 1.0, 0, 0, 0, 0, 0, 0, 1])  # beyond the ground truth
with open(here / "est.txt", "w") as f:
    f.write("# estimate: ground truth under a similarity, noise, drift, jitter, gaps\n")
    for r in rows:
        f.write(" ".join(f"{x:.9f}" for x in r) + "\n")
