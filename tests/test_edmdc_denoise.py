"""EDMDc's ``denoise=`` option and the smoothers of idcontrol.models.smoothing."""

from __future__ import annotations

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.data import Trajectory
from idcontrol.errors import DataError, IncompatibleError, UnknownNameError
from idcontrol.models.edmdc import fit_edmdc
from idcontrol.models.smoothing import SmootherNoise, noise_covariances, rts_smooth, savgol_smooth

# A system that is exactly linear in the lifting z = [x1, x2, x1^2]:
# x1+ = a x1, x2+ = b x2 + c x1^2 + u, so (x1^2)+ = a^2 x1^2.
_A, _B, _C = 0.95, 0.8, 0.5
A_TRUE = np.array([[_A, 0, 0], [0, _B, _C], [0, 0, _A * _A]])
B_TRUE = np.array([[0.0], [1.0], [0.0]])
SQUARE = ("x1_sq", lambda x: x[:, 0] ** 2, lambda x: x[0] ** 2)


def _lifted_linear_data(seed, noise, n_traj=60, n_steps=50):
    rng = np.random.default_rng(seed)
    clean, noisy = [], []
    for _ in range(n_traj):
        x = np.empty((n_steps + 1, 2))
        x[0] = rng.uniform(-1, 1, 2)
        u = rng.uniform(-1, 1, (n_steps, 1))
        for k in range(n_steps):
            x[k + 1] = [_A * x[k, 0], _B * x[k, 1] + _C * x[k, 0] ** 2 + u[k, 0]]
        clean.append(Trajectory(x=x, u=u, dt=0.1))
        noisy.append(Trajectory(x=x + noise * rng.standard_normal(x.shape), u=u, dt=0.1))
    return clean, noisy


def _rel_err(model):
    return np.linalg.norm(model.A - A_TRUE) / np.linalg.norm(A_TRUE)


def test_rts_denoising_removes_most_of_the_least_squares_noise_bias():
    err = {"lstsq": [], "rts": []}
    noise_std = []
    for seed in range(3):
        _, noisy = _lifted_linear_data(seed, 0.05)
        err["lstsq"].append(_rel_err(fit_edmdc(noisy, observables=[SQUARE])))
        model = fit_edmdc(noisy, observables=[SQUARE], denoise="rts")
        err["rts"].append(_rel_err(model))
        assert model.info["denoise"]["kind"] == "rts" and model.info["denoise"]["passes"] == 3
        noise_std.append(model.info["denoise"]["noise_std"])
        np.testing.assert_allclose(model.B, B_TRUE, atol=0.05)
    mean = {m: float(np.mean(v)) for m, v in err.items()}
    print("mean relative error of A:", mean)
    assert mean["lstsq"] > 0.025                 # least squares is visibly biased here
    assert mean["rts"] < mean["lstsq"] / 3       # measured: 0.032 against 0.0054
    # the smoother's measurement-noise estimate (lag-one residual covariance) finds the true 0.05
    np.testing.assert_allclose(noise_std, 0.05, rtol=0.1)


def test_rts_denoising_leaves_noise_free_data_as_it_is():
    # No measurement noise shows in the residuals' lag-one covariance, so no state is
    # smoothed and the fit is least squares on the data as measured.
    clean, _ = _lifted_linear_data(0, 0.0, n_traj=10)
    plain = fit_edmdc(clean, observables=[SQUARE])
    denoised = fit_edmdc(clean, observables=[SQUARE], denoise="rts")
    np.testing.assert_allclose(denoised.info["denoise"]["noise_std"], 0.0, atol=1e-6)
    np.testing.assert_allclose(denoised.A, plain.A, atol=1e-8)
    np.testing.assert_allclose(denoised.B, plain.B, atol=1e-8)


def test_denoise_composes_with_the_regression_method():
    _, noisy = _lifted_linear_data(0, 0.05, n_traj=20)
    lstsq = fit_edmdc(noisy, observables=[SQUARE], denoise="rts")
    iv = fit_edmdc(noisy, observables=[SQUARE], denoise="rts", method="iv")
    assert iv.info["method"] == "iv" and lstsq.info["method"] == "lstsq"
    assert not np.allclose(iv.A, lstsq.A)
    one = fit_edmdc(noisy, observables=[SQUARE], denoise="rts", denoise_passes=1)
    assert one.info["denoise"]["passes"] == 1 and not np.allclose(one.A, lstsq.A)


def _linear_system(seed, n=40, clipped_at=None):
    rng = np.random.default_rng(seed)
    A = np.array([[1.0, 0.1], [-0.2, 0.9]])
    B = np.array([[0.0], [0.1]])
    x = np.zeros((n + 1, 2))
    u = rng.standard_normal((n, 1))
    for k in range(n):
        x[k + 1] = A @ x[k] + B @ u[k] + 0.05 * rng.standard_normal(2)
    clipped = np.zeros(n, bool)
    if clipped_at is not None:
        clipped[clipped_at] = True
    y = x + 0.2 * rng.standard_normal(x.shape)
    return A, B, Trajectory(x=y, u=u, dt=0.1, clipped=clipped), x


def test_rts_smoother_is_the_gaussian_maximum_a_posteriori_estimate():
    # The RTS smoother minimises sum |y_k - x_k|^2_R^-1 + |x_{k+1} - A x_k - B u_k|^2_Q^-1
    # + |x_0 - m|^2_P0^-1 (prior: the data's mean and spread); solved here as one
    # weighted least-squares problem in all states at once.
    A, B, tr, _ = _linear_system(0)
    Q, R = np.diag([0.05**2, 0.08**2]), np.diag([0.2**2, 0.3**2])
    smoothed = rts_smooth(tr, lambda x, u: x @ A.T + u @ B.T, lambda x, u: A, SmootherNoise(Q=Q, R=R))[0]
    n, n_x = tr.x.shape
    m, P0 = tr.x.mean(axis=0), np.diag(tr.x.var(axis=0) + np.diag(R))
    rows, rhs = [], []

    def block(weight_inv, coeffs, target):
        L = np.linalg.cholesky(np.linalg.inv(weight_inv))
        row = np.zeros((n_x, n * n_x))
        for i, c in coeffs:
            row[:, i * n_x:(i + 1) * n_x] = L.T @ c
        rows.append(row)
        rhs.append(L.T @ target)

    block(P0, [(0, np.eye(n_x))], m)
    for k in range(n):
        block(R, [(k, np.eye(n_x))], tr.x[k])
    for k in range(n - 1):
        block(Q, [(k + 1, np.eye(n_x)), (k, -A)], B @ tr.u[k])
    xs = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0].reshape(n, n_x)
    np.testing.assert_allclose(smoothed.x, xs, atol=1e-9)
    assert smoothed.u is tr.u or np.array_equal(smoothed.u, tr.u)


def test_rts_smoother_does_not_predict_across_a_limit():
    A, B, tr, _ = _linear_system(1, clipped_at=19)
    noise = SmootherNoise(Q=0.05**2 * np.eye(2), R=0.2**2 * np.eye(2))
    args = (lambda x, u: x @ A.T + u @ B.T, lambda x, u: A, noise)
    whole = rts_smooth(tr, *args)[0]
    first = Trajectory(x=tr.x[:20], u=tr.u[:19], dt=0.1)
    second = Trajectory(x=tr.x[20:], u=tr.u[20:], dt=0.1)
    parts = rts_smooth([first, second], *args)
    np.testing.assert_allclose(whole.x, np.vstack([p.x for p in parts]), atol=1e-12)


def test_estimated_noise_covariances_and_smoothing_reduce_the_error():
    A, B, _, _ = _linear_system(0)
    trajs, truth = [], []
    for seed in range(20):
        _, _, tr, x = _linear_system(seed, n=1000)
        trajs.append(tr)
        truth.append(x)
    step, jac = (lambda x, u: x @ A.T + u @ B.T), (lambda x, u: A)
    noise = noise_covariances(trajs, step, jac)
    # the true levels: measurement 0.2, process 0.05 (Q is a small difference of large moments)
    np.testing.assert_allclose(np.sqrt(np.diag(noise.R)), 0.2, rtol=0.05)
    np.testing.assert_allclose(np.sqrt(np.diag(noise.Q)), 0.05, rtol=0.25)
    smoothed = rts_smooth(trajs, step, jac, noise)
    raw = np.sqrt(np.mean([(tr.x - x) ** 2 for tr, x in zip(trajs, truth)]))
    rts = np.sqrt(np.mean([(s.x - x) ** 2 for s, x in zip(smoothed, truth)]))
    assert rts < raw / 2, (rts, raw)


def test_savgol_smoothing_reduces_noise_on_a_slow_signal():
    rng = np.random.default_rng(0)
    t = np.arange(401) * 0.01
    x = np.stack([np.sin(t), np.cos(2 * t)], axis=1)
    tr = Trajectory(x=x + 0.05 * rng.standard_normal(x.shape), u=rng.standard_normal((400, 1)), dt=0.01)
    smoothed = savgol_smooth(tr, 31)[0]
    assert np.sqrt(np.mean((smoothed.x - x) ** 2)) < 0.3 * 0.05
    model = ic.identify("edmdc", tr, observables="state", denoise="savgol", savgol_window=31)
    assert model.info["denoise"] == {"kind": "savgol", "window": 31}


def test_denoise_options_are_checked():
    _, noisy = _lifted_linear_data(0, 0.05, n_traj=2, n_steps=10)
    with pytest.raises(UnknownNameError, match="rts"):
        fit_edmdc(noisy, denoise="kalman")
    with pytest.raises(DataError, match="denoise_passes"):
        fit_edmdc(noisy, denoise="rts", denoise_passes=0)
    with pytest.raises(DataError, match="denoise_passes"):
        fit_edmdc(noisy, denoise="rts", denoise_passes=True)
    with pytest.raises(IncompatibleError, match="denoise_passes applies to denoise='rts'"):
        fit_edmdc(noisy, denoise_passes=2)
    with pytest.raises(IncompatibleError, match="savgol_window applies to denoise='savgol'"):
        fit_edmdc(noisy, denoise="rts", savgol_window=21)
    with pytest.raises(DataError, match="odd"):
        fit_edmdc(noisy, denoise="savgol", savgol_window=4)
    with pytest.raises(DataError, match="savgol_window"):
        fit_edmdc(noisy, denoise="savgol", savgol_window=1)
    with pytest.raises(DataError, match=r"shortest trajectory \(11\), received 15"):
        fit_edmdc(noisy, denoise="savgol")
