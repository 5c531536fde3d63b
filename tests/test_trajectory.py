"""Trajectory errors with known answers (issue 35): a rigidly moved copy of a trajectory has no ATE and no
relative error; steps lengthened by 1 % give 1 % translation error on a straight path; the devkit's segment
rule; KITTI files read and refused as they should be."""

from __future__ import annotations

import json

import numpy as np
import pytest

from scanqc.registration import InputError
from scanqc.registration.sequence.trajectory import read_kitti, trajectory_error, write_kitti

from .test_cli import scanqc


def loop(n: int = 400, radius: float = 200.0) -> np.ndarray:
    """A closed circle of n poses driven along it (heading tangent), with a little height and pitch."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = radius * np.sin(a), radius * (1 - np.cos(a)), 2.0 * np.sin(3 * a)
    c, s = np.cos(a), np.sin(a)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    return T


def test_a_rigidly_moved_trajectory_has_no_error():
    gt = loop()
    M = np.eye(4)
    M[:3, :3] = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    M[:3, 3] = [10, -5, 3]
    e = trajectory_error(np.einsum("ij,njk->nik", M, gt), gt)
    assert e.ate_rmse < 1e-9 and e.translation_pct < 1e-9 and e.rotation_deg_per_m < 1e-9
    assert e.lengths == (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)  # a 1257 m loop: KITTI's own
    np.testing.assert_allclose(e.alignment, np.linalg.inv(M), atol=1e-9)


def test_steps_one_percent_long_are_one_percent_translation_error():
    n = 1001
    gt = np.tile(np.eye(4), (n, 1, 1))
    gt[:, 0, 3] = np.arange(n) * 1.0  # 1000 m straight ahead
    est = gt.copy()
    est[:, 0, 3] *= 1.01
    e = trajectory_error(est, gt)
    assert e.translation_pct == pytest.approx(1.0, abs=1e-9) and e.rotation_deg_per_m == pytest.approx(0.0, abs=1e-12)
    assert e.ate_max == pytest.approx(5.0, abs=1e-9)  # the aligned drift: +-half of the 10 m at the ends
    # a 299 m path: segments of 10-80 % of it, each error over its nominal length, as the devkit divides
    short = trajectory_error(est[:300], gt[:300])
    assert short.lengths == (29.9, 59.8, 89.7, 120.0, 150.0, 179.0, 209.0, 239.0)
    assert 1.0 <= short.translation_pct < 1.01


def test_cli_and_files(tmp_path):
    gt, est = loop(), loop()
    est[:, :3, 3] += np.random.default_rng(0).normal(0, 0.1, (len(est), 3))
    write_kitti(tmp_path / "gt.txt", gt)
    write_kitti(tmp_path / "est.txt", est)
    p = scanqc("trajectory-error", tmp_path / "est.txt", tmp_path / "gt.txt", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["frames"] == 400 and set(d) >= {"frames", "ate", "kitti"}
    assert 0.1 < d["ate"]["rmse"] < 0.2 and set(d["ate"]) == {"rmse", "mean", "max"}
    assert {"translation_pct", "rotation_deg_per_m"} <= set(d["kitti"])
    np.testing.assert_allclose(read_kitti(tmp_path / "gt.txt"), gt, atol=1e-6)
    (tmp_path / "short.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    p = scanqc("trajectory-error", tmp_path / "short.txt", tmp_path / "gt.txt")
    assert p.returncode == 2 and "must match" in p.stderr
    (tmp_path / "bad.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    p = scanqc("trajectory-error", tmp_path / "bad.txt", tmp_path / "gt.txt")
    assert p.returncode == 2 and "line 1" in p.stderr
    with pytest.raises(InputError, match="not a rotation"):
        (tmp_path / "skew.txt").write_text("2 0 0 0 0 1 0 0 0 0 1 0\n")
        read_kitti(tmp_path / "skew.txt")


def test_the_sparse_pose_graph_closes_a_loop_as_open3d_does():
    """A 60-node circle with noisy odometry and one true loop edge: the optimised graph ends where it began, its
    positions within a few centimetres of Open3D's dense Levenberg-Marquardt, and far nearer the truth than the
    odometry; a graph of 3,000 nodes is solved (sparse: Open3D's dense one would need gigabytes)."""
    o3d = pytest.importorskip("open3d")
    from scanqc.registration.sequence.posegraph import _exps, optimise_graph

    rng, n = np.random.default_rng(0), 60
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    truth = np.tile(np.eye(4), (n, 1, 1))
    truth[:, :3, :3] = [
        [
            [np.cos(t + np.pi / 2), -np.sin(t + np.pi / 2), 0],
            [np.sin(t + np.pi / 2), np.cos(t + np.pi / 2), 0],
            [0, 0, 1],
        ]
        for t in a
    ]
    truth[:, :3, 3] = np.c_[30 * np.cos(a), 30 * np.sin(a), np.zeros(n)]
    steps = np.einsum("nab,nbc->nac", np.linalg.inv(truth[:-1]), truth[1:])
    steps = np.einsum(
        "nab,nbc->nac", steps, _exps(np.c_[rng.normal(0, 0.003, (n - 1, 3)), rng.normal(0, 0.02, (n - 1, 3))])
    )
    odo = [truth[0]]
    for s in steps:
        odo.append(odo[-1] @ s)
    odo = np.array(odo)
    loop = np.linalg.inv(truth[0]) @ truth[-1]
    edges = np.r_[np.c_[np.arange(n - 1), np.arange(1, n)], [[0, n - 1]]]
    X = optimise_graph(odo, edges, np.r_[steps, loop[None]], np.r_[np.zeros(n - 1, bool), True])
    rms = lambda P: np.sqrt(np.mean(np.sum((P[:, :3, 3] - truth[:, :3, 3]) ** 2, 1)))  # noqa: E731
    assert (
        np.linalg.norm(X[-1, :3, 3] - truth[-1, :3, 3]) < 1e-3 < 1.0 < np.linalg.norm(odo[-1, :3, 3] - truth[-1, :3, 3])
    )
    assert rms(X) < 0.2 * rms(odo)
    np.testing.assert_allclose(X[0], odo[0], atol=1e-12)  # node 0 held
    reg = o3d.pipelines.registration
    g = reg.PoseGraph()
    for P in odo:
        g.nodes.append(reg.PoseGraphNode(P))
    for k in range(1, n):
        g.edges.append(reg.PoseGraphEdge(k - 1, k, np.linalg.inv(steps[k - 1]), np.eye(6) * 1e4, uncertain=False))
    g.edges.append(reg.PoseGraphEdge(0, n - 1, np.linalg.inv(loop), np.eye(6) * 1e4, uncertain=True))
    option = reg.GlobalOptimizationOption(max_correspondence_distance=1.0, edge_prune_threshold=0.25, reference_node=0)
    reg.global_optimization(
        g, reg.GlobalOptimizationLevenbergMarquardt(), reg.GlobalOptimizationConvergenceCriteria(), option
    )
    O = np.array([np.asarray(nd.pose) for nd in g.nodes])
    assert np.abs(O[:, :3, 3] - X[:, :3, 3]).max() < 0.05
    big = 3000
    chain = np.tile(steps[0], (big - 1, 1, 1))
    P = [np.eye(4)]
    for s in chain:
        P.append(P[-1] @ s)
    P = np.array(P)
    le = np.c_[np.arange(0, big - 500, 10), np.arange(500, big, 10)]
    meas = np.einsum("nab,nbc->nac", np.linalg.inv(P[le[:, 0]]), P[le[:, 1]])
    edges = np.r_[np.c_[np.arange(big - 1), np.arange(1, big)], le]
    Y = optimise_graph(P, edges, np.r_[chain, meas], np.r_[np.zeros(big - 1, bool), np.ones(len(le), bool)])
    np.testing.assert_allclose(Y, P, atol=1e-6)  # a consistent graph stays as it is
