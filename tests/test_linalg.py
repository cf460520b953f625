"""Scalar-generic linear algebra: the AutoDiffXd path equals LAPACK in value and derivative."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff

from primo.systems.numerics import linalg

RTOL = 1e-10  # values: both paths are backward stable at these sizes
FD_TOL = 1e-6  # derivatives vs central differences with h = 1e-6


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def _autodiff_matrix(A):
    """A as AutoDiffXd whose derivatives are w.r.t. its own entries (row-major)."""
    return InitializeAutoDiff(A.reshape(-1)).reshape(A.shape)


def _value(X):
    return np.asarray(ExtractValue(X), dtype=float).reshape(np.shape(X))


def _grad(X):
    return ExtractGradient(np.asarray(X).reshape(-1))


def _fd_grad(f, A, h=1e-6):
    cols = []
    for k in range(A.size):
        dA = np.zeros(A.size)
        dA[k] = h
        dA = dA.reshape(A.shape)
        cols.append(((f(A + dA) - f(A - dA)) / (2 * h)).reshape(-1))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("n", [1, 3, 6])
def test_cholesky_autodiff_matches_lapack(n):
    """The object-path Cholesky equals numpy's and its derivative equals central differences."""
    rng = np.random.default_rng(n)
    A = _spd(rng, n)
    L = linalg.cholesky(_autodiff_matrix(A))
    np.testing.assert_allclose(_value(L), np.linalg.cholesky(A), rtol=RTOL, atol=1e-12)
    # Symmetric perturbations only make sense for Cholesky: differentiate A ↦ chol((A+Aᵀ)/2).
    sym = lambda X: np.linalg.cholesky((X + X.T) / 2)  # noqa: E731
    Ls = linalg.cholesky((_autodiff_matrix(A) + _autodiff_matrix(A).T) / 2)
    np.testing.assert_allclose(_grad(Ls), _fd_grad(sym, A), atol=FD_TOL)


def test_cholesky_rejects_indefinite():
    """A non positive-definite matrix raises LinAlgError on both paths."""
    A = np.diag([1.0, -1.0])
    with pytest.raises(linalg.LinAlgError):
        linalg.cholesky(A)
    with pytest.raises(linalg.LinAlgError):
        linalg.cholesky(_autodiff_matrix(A))


def test_solve_spd_and_inverse():
    """solve_spd / inv_spd agree with numpy.linalg.solve / inv on both paths, derivatives too."""
    rng = np.random.default_rng(1)
    A = _spd(rng, 5)
    b = rng.normal(size=5)
    Aad = _autodiff_matrix(A)
    np.testing.assert_allclose(_value(linalg.solve_spd(Aad, b)), np.linalg.solve(A, b), rtol=RTOL)
    np.testing.assert_allclose(linalg.solve_spd(A, b), np.linalg.solve(A, b), rtol=RTOL)
    np.testing.assert_allclose(_value(linalg.inv_spd(Aad)), np.linalg.inv(A), rtol=1e-9)
    sym = lambda X: np.linalg.solve((X + X.T) / 2, b)  # noqa: E731
    x = linalg.solve_spd((Aad + Aad.T) / 2, b)
    np.testing.assert_allclose(_grad(x), _fd_grad(sym, A), atol=FD_TOL)


def test_general_solve_with_pivoting():
    """LU with partial pivoting (object path) solves a matrix that needs row exchanges."""
    rng = np.random.default_rng(2)
    A = rng.normal(size=(4, 4))
    A[0, 0] = 0.0  # forces a pivot
    B = rng.normal(size=(4, 2))
    X = linalg.solve(_autodiff_matrix(A), B)
    np.testing.assert_allclose(_value(X), np.linalg.solve(A, B), rtol=1e-9)
    np.testing.assert_allclose(_grad(X), _fd_grad(lambda Y: np.linalg.solve(Y, B), A), atol=FD_TOL)
    with pytest.raises(linalg.LinAlgError):
        linalg.solve(_autodiff_matrix(np.ones((3, 3))), np.ones(3))


@pytest.mark.parametrize("shape", [(5, 3), (3, 5), (4, 4)])
def test_qr_autodiff_matches_lapack(shape):
    """Householder QR on AutoDiffXd reproduces LAPACK's Q and R (same signs) and A = QR."""
    rng = np.random.default_rng(sum(shape))
    A = rng.normal(size=shape)
    Q, R = linalg.qr(_autodiff_matrix(A))
    Qn, Rn = np.linalg.qr(A)
    np.testing.assert_allclose(_value(Q) @ _value(R), A, atol=1e-12)
    np.testing.assert_allclose(np.abs(_value(R)), np.abs(Rn), atol=1e-10)
    signs = np.sign(np.diag(Rn)) * np.sign(np.diag(_value(R)))
    np.testing.assert_allclose(_value(Q) * signs, Qn, atol=1e-10)
    np.testing.assert_allclose(
        _grad(Q @ R), _fd_grad(lambda Y: Y, A), atol=1e-9
    )  # d(QR)/dA = identity


def test_triangular_solve_transposed():
    """solve_triangular with trans=True solves Lᵀ x = b on both paths."""
    rng = np.random.default_rng(3)
    L = np.tril(rng.normal(size=(4, 4))) + 4 * np.eye(4)
    b = rng.normal(size=4)
    expected = np.linalg.solve(L.T, b)
    np.testing.assert_allclose(linalg.solve_triangular(L, b, trans=True), expected, rtol=RTOL)
    Lad = np.array([[AutoDiffXd(v) for v in row] for row in L], dtype=object)
    np.testing.assert_allclose(
        _value(linalg.solve_triangular(Lad, b, trans=True)), expected, rtol=RTOL
    )


def test_block_diag_of_object_blocks_equals_scipy():
    """Object (AutoDiffXd) blocks of sizes 2 and 3 land where scipy puts the float ones."""
    import scipy.linalg
    from pydrake.autodiffutils import AutoDiffXd

    rng = np.random.default_rng(7)
    A, B = rng.normal(size=(2, 2)), rng.normal(size=(3, 3))
    expected = scipy.linalg.block_diag(A, B)
    as_ad = np.vectorize(lambda v: AutoDiffXd(v, np.zeros(1)), otypes=[object])
    out = linalg.block_diag([as_ad(A), as_ad(B)])
    assert out.shape == (5, 5)
    values = np.vectorize(lambda v: v.value() if hasattr(v, "value") else float(v))(out)
    np.testing.assert_array_equal(values, expected)
    np.testing.assert_array_equal(linalg.block_diag([A, B]), expected)


def test_cholesky_pivot_floor_refuses_a_matrix_singular_to_roundoff():
    """pivot_rtol refuses a pivot positive by roundoff only, on both paths; 0 accepts it."""
    v = np.array([1.0, 2.0, 3.0])
    A = np.outer(v, v) + np.diag([0.0, 0.0, 1e-14])  # last pivot 1e-14 ≤ 1e-12 · 9
    linalg.cholesky(A + np.eye(3) * 1e-13)  # positive (by roundoff) without the floor
    for X in (A + np.eye(3) * 1e-13, _autodiff_matrix(A + np.eye(3) * 1e-13)):
        with pytest.raises(linalg.LinAlgError):
            linalg.cholesky(X, pivot_rtol=1e-12)
    linalg.cholesky(_spd(np.random.default_rng(0), 4), pivot_rtol=1e-12)


def test_range_basis_float_and_autodiff_paths_agree():
    """range_basis: the same rank, permutation and span on both paths (dependent columns)."""
    rng = np.random.default_rng(11)
    A = rng.normal(size=(6, 4))
    A[:, 3] = A[:, 0] - 2.0 * A[:, 1]  # rank 3: the pivoted route
    floats = linalg.range_basis(A)
    objects = linalg.range_basis(_autodiff_matrix(A))
    assert floats.rank == objects.rank == 3
    np.testing.assert_array_equal(floats.perm, objects.perm)
    Qf, Qo = floats.Q, _value(objects.Q)
    np.testing.assert_allclose(Qf @ Qf.T, Qo @ Qo.T, atol=1e-12)
    np.testing.assert_allclose(floats.pinv_apply(np.eye(6)), np.linalg.pinv(A), atol=1e-10)
    assert linalg.pivoted_rank(np.array([3.0, 2.0, 1e-12]), 1e-9) == 2
    with pytest.raises(linalg.LinAlgError):
        linalg.full_column_rank_pinv(A)
    np.testing.assert_allclose(
        linalg.full_column_rank_pinv(A[:, :3]), np.linalg.pinv(A[:, :3]), atol=1e-12
    )


def test_compiled_kernels_equal_the_lapack_building_blocks():
    """numerics.compiled's Cholesky, solves, SPD inverse and Householder QR = linalg's (1e-12)."""
    from primo.systems.numerics import compiled

    rng = np.random.default_rng(12)
    A = _spd(rng, 6)
    b, B = rng.normal(size=6), rng.normal(size=(6, 3))
    L, ok = compiled.cholesky_lower(A, compiled.CHOLESKY_PIVOT_RTOL)
    assert ok
    np.testing.assert_allclose(L, linalg.cholesky(A), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        compiled.solve_lower(L, b), linalg.solve_triangular(L, b), rtol=1e-12
    )
    np.testing.assert_allclose(
        compiled.solve_lower_columns(L, B), linalg.solve_triangular(L, B), rtol=1e-12
    )
    np.testing.assert_allclose(
        compiled.solve_lower_t(L, b), linalg.solve_triangular(L, b, trans=True), rtol=1e-12
    )
    np.testing.assert_allclose(compiled.cho_solve(L, b), linalg.solve_spd(A, b), rtol=1e-12)
    np.testing.assert_allclose(compiled.spd_inverse_from_factor(L), linalg.inv_spd(A), rtol=1e-12)
    J = rng.normal(size=(3, 6))  # rows: Householder QR of Jᵀ
    work, taus, d_min, d_max = compiled.qr_of_rows(J)
    packed, tau = linalg.householder_qr(J.T)
    np.testing.assert_allclose(taus, tau, rtol=1e-12)
    np.testing.assert_allclose(np.triu(work.T[:3]), np.triu(packed[:3]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        compiled.householder_q(work, taus, 3), linalg.householder_q(packed, tau), atol=1e-14
    )
    assert d_min == np.abs(np.diag(packed)).min() and d_max == np.abs(np.diag(packed)).max()
    assert not compiled.cholesky_lower(np.ones((2, 2)), 0.0)[1]
