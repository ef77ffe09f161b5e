"""The measurement operator of Eq. (3): frames ``omega`` of a cosine family.

Under the frequency patterns of Eq. (5) a pixel records, after removing its
mean ``F + rho / 2`` (the backdrop's DC: ``sum W_row = 1``),

    y(t) = Re( sum_f X_f exp(2 pi i f t / N) ),  t in omega,

where ``X_f = (1/2) sum_p w_{f,p} exp(i phi_p)`` gathers the weights of the
rows (or columns) with frequency ``f`` over the ``k`` regions. This is
``C - F = D(omega, :) X`` of Eq. (3) restricted to the band of frequencies the
backdrop uses (``f_offset + 1 .. f_offset + n/k``), with conjugate symmetry
folded in: the unknowns are ``n/k`` complex numbers, the data ``M`` reals.

The operator acts on batches: ``X`` is ``(B, K)`` complex, ``y`` is ``(B, M)``
real, and every pixel shares the matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.fft


@dataclass(frozen=True)
class FrequencyOperator:
    """``y = Re(E X)`` with ``E[t, f] = exp(2 pi i f t / N)`` (Eq. (3)).

    Parameters
    ----------
    omega : ndarray of int, shape (M,)
        Captured frame ids in ``0..N-1``.
    freqs : ndarray of int, shape (K,)
        The band's frequencies.
    N : int
        Period.
    """

    omega: np.ndarray
    freqs: np.ndarray
    N: int
    fft: bool | None = None

    @cached_property
    def use_fft(self) -> bool:
        """Apply :meth:`forward` and the adjoints by FFT (``fft`` None: where :data:`FFT_FACTOR` says it is cheaper)."""
        if self.fft is not None:
            return bool(self.fft)
        M, K = len(self.omega), len(self.freqs)
        return M * K > FFT_FACTOR * self.N * np.log2(self.N)

    def _spectrum(self, y: np.ndarray) -> np.ndarray:
        """``sum_t y_t exp(-2 pi i f t / N)`` at the band's frequencies: the zero-filled frames' FFT."""
        full = np.zeros((len(y), self.N))
        full[:, np.asarray(self.omega)] = y
        return scipy.fft.rfft(full, axis=1)[:, np.asarray(self.freqs)]

    @cached_property
    def E(self) -> np.ndarray:
        """``(M, K)`` complex measurement matrix."""
        return np.exp(2j * np.pi * np.outer(np.asarray(self.omega), np.asarray(self.freqs)) / self.N)

    @cached_property
    def real(self) -> np.ndarray:
        """``(M, 2K)`` real matrix acting on ``[Re X, Im X]`` interleaved per frequency."""
        E = self.E
        R = np.empty((E.shape[0], 2 * E.shape[1]))
        R[:, 0::2] = E.real
        R[:, 1::2] = -E.imag
        return R

    @cached_property
    def gram(self) -> np.ndarray:
        """``A^T A`` of the real matrix, ``(2K, 2K)``: least squares on any support gathers from it."""
        return self.real.T @ self.real

    @cached_property
    def gram_tables(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T (2, 3N), freqs)``: ``T[0, d + N] = sum_t cos(2 pi d t / N)`` over the frames and ``T[1, d + N]``
        the sines, ``d`` in ``[-N, 2N)``; each entry of :attr:`gram` is half a sum or difference of two of them
        (at the frequencies' difference and sum), which the compiled least squares read instead of the matrix
        (:func:`extract.solvers.kernels.normal_solve`)."""
        d = np.arange(-self.N, 2 * self.N, dtype=np.int64)
        angle = 2 * np.pi * ((d[:, None] * np.asarray(self.omega, np.int64)[None, :]) % self.N) / self.N
        return np.stack([np.cos(angle).sum(axis=1), np.sin(angle).sum(axis=1)]), np.asarray(self.freqs, np.int64)

    @cached_property
    def frame_parts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(cos table (K, N), frame ids (M,), real matrix transposed (2K, M))``: what the compiled DGS needs to
        solve a support on the frames' side (``A_S A_S^T`` is a sum of the table's rows, at the frames' differences).
        """
        f, d = np.asarray(self.freqs, np.int64), np.arange(self.N, dtype=np.int64)
        table = np.cos(2 * np.pi * ((f[:, None] * d[None, :]) % self.N) / self.N)
        return table, np.asarray(self.omega, np.int64), np.ascontiguousarray(self.real.T)

    def real_adjoint(self, y: np.ndarray) -> np.ndarray:
        """``(B, M)`` -> ``(B, 2K)``: ``A^T y`` in the interleaved real layout."""
        if not self.use_fft:
            return y @ self.real
        F = self._spectrum(y)
        out = np.empty((len(y), 2 * F.shape[1]))
        out[:, 0::2], out[:, 1::2] = F.real, F.imag  # the columns are cos and -sin: Re and Im of the spectrum
        return out

    def residual_correlation(self, Aty: np.ndarray, X: np.ndarray) -> np.ndarray:
        """``A^T (y - A X)`` as ``(B, K)`` complex, from ``A^T y`` and the Gram matrix.

        ``X`` is sparse in greedy solvers, so ``X_real @ (A^T A)`` as a sparse
        product costs ``nnz x 2K`` instead of the dense ``M x K`` of a forward
        and an adjoint product.
        """
        import scipy.sparse as sp

        B, K = X.shape
        xr = np.empty((B, 2 * K))
        xr[:, 0::2], xr[:, 1::2] = X.real, X.imag
        c = Aty - sp.csr_matrix(xr) @ self.gram
        return c[:, 0::2] + 1j * c[:, 1::2]

    @cached_property
    def lipschitz(self) -> float:
        """``||A||^2``: the step-size bound of gradient methods."""
        return float(np.linalg.norm(self.real, 2) ** 2)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.omega), len(self.freqs)

    #: Reals per unknown (a complex frequency is two), the dtype of ``X``, and the layout of the groups
    #: for the group prior (None: a line, neighbouring frequencies are neighbouring backdrop rows).
    group_size = 2
    dtype = complex
    grid = None

    def gram_block(self, cols: np.ndarray) -> np.ndarray:
        """``(B, s, s)`` entries of :attr:`gram` at each pixel's real columns ``cols`` ``(B, s)``."""
        return self.gram[cols[:, :, None], cols[:, None, :]]

    def gram_rows(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        """``(grams (1, 2K, 2K), which one each of B pixels uses)``: the form the compiled solves take."""
        return self.gram[None], np.zeros(B, np.int64)

    def take(self, idx: np.ndarray) -> FrequencyOperator:
        """The operator of a subset of the pixels: every pixel shares this one."""
        return self

    def forward(self, X: np.ndarray) -> np.ndarray:
        """``(B, K)`` complex -> ``(B, M)`` real."""
        if not self.use_fft:
            return (X @ self.E.T).real
        # Re sum_f X_f e^{+i theta} = (N / 2) irfft(Z) for a spectrum Z holding X on the band (no DC, no Nyquist)
        Z = np.zeros((len(X), self.N // 2 + 1), complex)
        Z[:, np.asarray(self.freqs)] = X
        return (self.N / 2) * scipy.fft.irfft(Z, n=self.N, axis=1)[:, np.asarray(self.omega)]

    def adjoint(self, y: np.ndarray) -> np.ndarray:
        """``(B, M)`` real -> ``(B, K)`` complex, the adjoint for the real inner product."""
        return self._spectrum(y) if self.use_fft else y @ self.E.conj()


#: FFT instead of the dense products where ``M K > FFT_FACTOR N log2 N``: measured (``benchmarks/fft_operator.py``,
#: one core) the FFT wins only near full sampling, since the periods have large prime factors (1055 = 5 x 211,
#: 543 = 3 x 181) and a length-N transform costs several times a power of two's.
FFT_FACTOR = 30.0


def band(n: int, k: int, f_offset: int) -> np.ndarray:
    """Frequencies of one region: ``f_offset + 1 .. f_offset + n/k`` (Section 5)."""
    return f_offset + 1 + np.arange(n // k)


def dottest(forward, adjoint, x: np.ndarray, y: np.ndarray, rtol: float = 1e-10) -> bool:
    """``<A x, y> == <x, A^H y>`` under the real inner product ``Re <a, b>`` (pylops' ``dottest``).

    Parameters
    ----------
    forward, adjoint : callable
        ``A`` and its adjoint, each on a batch (first axis: items).
    x, y : ndarray
        A point of the domain (real or complex) and of the range.
    """
    lhs = np.vdot(y, forward(x)).real
    rhs = np.vdot(adjoint(y), x).real
    return bool(abs(lhs - rhs) <= rtol * max(abs(lhs), abs(rhs), 1.0))


#: :class:`BlockOperator`'s products for ``cols`` go through the union of the pixels' columns while it holds at
#: most this many times a pixel's columns, else through each pixel's own matrix.
UNION_COLUMNS = 32


@dataclass(frozen=True)
class BlockOperator:
    """``y = A w`` for real block weights ``w``: Duan et al.'s spatial measurement, one matrix or one per pixel.

    Under random block backdrops a pixel records, after removing its mean
    ``F + rho / 2``, ``y_j = sum_b w_b (phi_jb - 1/2)`` for the weights ``w_b``
    its transport puts on each backdrop block (``rho`` absorbed in ``w``). The
    operator serves the solvers of :mod:`extract.solvers` like
    :class:`FrequencyOperator`, with real unknowns (``group_size = 1``) laid
    out on ``grid`` for the group prior (neighbouring blocks on the backdrop).

    Parameters
    ----------
    A : ndarray, shape (M, K) or (B, M, K)
        One measurement matrix for every pixel, or one per pixel (each
        pixel's own candidate blocks: the fine level of the hierarchy).
    grid : tuple of int
        Shape of the ``K`` groups, e.g. ``(1, G, G)`` or ``(C, f, f)``: the
        group prior scores each block with its neighbours along the last two axes.
    G : ndarray, optional
        ``A^T A`` if already computed.
    rows : ndarray of int, optional
        For one matrix per pixel: which of ``A``'s pixels this operator's
        pixels are (:meth:`take` selects without copying the matrices).
    cols : ndarray of int, shape (B, K), optional
        With one matrix ``A`` of shape ``(M, L)``: each pixel's own ``K``
        columns of it (-1: a column of zeros). The pixels' matrices are never
        formed: their Gram matrices come from the Gram of the union of the
        columns or a product per pixel, whichever costs fewer products (the same
        numbers where the entries are +-1/2, as Duan et al.'s patterns: every sum exact).
    """

    A: np.ndarray
    grid: tuple
    G: np.ndarray | None = None
    rows: np.ndarray | None = None
    cols: np.ndarray | None = None

    group_size = 1
    dtype = float

    @property
    def batched(self) -> bool:
        return self.A.ndim == 3 or self.cols is not None

    @property
    def shape(self) -> tuple[int, int]:
        return self.A.shape[-2], (self.A.shape[-1] if self.cols is None else self.cols.shape[1])

    @cached_property
    def _union(self) -> tuple[np.ndarray, np.ndarray]:
        """``cols`` as ``(A_u (M, U), where (B, K))``: the columns any pixel uses, and each pixel's among them."""
        u, where = np.unique(self.cols, return_inverse=True)
        Au = self.A[:, np.maximum(u, 0)] * (u >= 0)
        return Au, where.reshape(self.cols.shape)

    @cached_property
    def gram(self) -> np.ndarray:
        """``A^T A``: ``(K, K)``, or ``(B, K, K)`` for every pixel of ``A`` (``rows`` aside)."""
        if self.G is not None:
            return self.G
        if self.cols is not None:
            return self._cols_gram()
        # matmul, not einsum: a batched BLAS product
        return np.matmul(self.A.transpose(0, 2, 1), self.A) if self.batched else self.A.T @ self.A

    def _cols_gram(self) -> np.ndarray:
        """The pixels' Gram matrices for ``cols``: from the union's Gram where its ``U^2`` products of columns
        are fewer than the pixels' ``B K^2`` (pixels that see neighbouring blocks), else a product per pixel."""
        Au, where = self._union
        if Au.shape[1] ** 2 <= where.size * where.shape[1]:
            return (Au.T @ Au)[where[:, :, None], where[:, None, :]]
        At = np.ascontiguousarray(Au.T)[where]  # (B, K, M): each pixel's matrix, transposed, contiguous
        return np.matmul(At, At.transpose(0, 2, 1))

    def _rows(self, B: int) -> np.ndarray:
        if self.rows is not None:
            return self.rows
        if self.cols is not None and B != len(self.cols):  # (a product per pixel would refuse it too)
            msg = f"{B} pixels given to an operator of {len(self.cols)}"
            raise ValueError(msg)
        return np.arange(B)

    def _matrices(self, B: int) -> np.ndarray:
        """This operator's ``B`` pixels' matrices (``A`` itself unless a subset was taken; with ``cols``, ``B``
        is checked against the operator's pixels)."""
        if self.cols is not None:
            Au, where = self._union
            return np.ascontiguousarray(Au.T)[where[self._rows(B)]].transpose(0, 2, 1)
        return self.A if self.rows is None else self.A[self.rows]

    def _through_union(self) -> bool:
        """Whether ``cols``' products go through the union's columns (one product, then each pixel's) rather
        than each pixel's own matrix: while the union is at most :data:`UNION_COLUMNS` times a pixel's
        columns (a BLAS product over the union costs about as much as gathering each pixel's matrix there)."""
        Au, where = self._union
        return Au.shape[1] <= UNION_COLUMNS * where.shape[1]

    def forward(self, X: np.ndarray) -> np.ndarray:
        """``(B, K)`` -> ``(B, M)``."""
        if not self.batched:
            return X @ self.A.T
        if self.cols is not None and self._through_union():  # each pixel's weights on the union's columns
            Au, where = self._union
            Xu = np.zeros((len(X), Au.shape[1]), np.result_type(X, Au))
            np.add.at(Xu, (np.arange(len(X))[:, None], where[self._rows(len(X))]), X)
            return Xu @ Au.T
        return np.matmul(self._matrices(len(X)), X[:, :, None])[..., 0]

    def adjoint(self, y: np.ndarray) -> np.ndarray:
        """``(B, M)`` -> ``(B, K)``."""
        if not self.batched:
            return y @ self.A
        if self.cols is not None and self._through_union():  # one product with the union, then each pixel's
            Au, where = self._union
            return np.take_along_axis(y @ Au, where[self._rows(len(y))], axis=1)
        return np.matmul(y[:, None, :], self._matrices(len(y)))[:, 0]

    real_adjoint = adjoint

    def gram_block(self, cols: np.ndarray) -> np.ndarray:
        if self.batched:
            return self.gram[self._rows(len(cols))[:, None, None], cols[:, :, None], cols[:, None, :]]
        return self.gram[cols[:, :, None], cols[:, None, :]]

    def gram_rows(self, B: int) -> tuple[np.ndarray, np.ndarray]:
        """``(grams (P, K, K), which one each of B pixels uses)``: the form the compiled solves take."""
        if self.batched:
            return self.gram, self._rows(B).astype(np.int64)
        return self.gram[None], np.zeros(B, np.int64)

    def residual_correlation(self, Aty: np.ndarray, X: np.ndarray) -> np.ndarray:
        """``A^T (y - A X)`` from ``A^T y`` and the Gram rows of each pixel's (few) non-zero weights."""
        if not self.batched:
            return Aty - X @ self.gram
        nz = X != 0
        size = int(nz.sum(axis=1).max()) if len(X) else 0
        if not size:
            return Aty.copy()
        S = np.argsort(~nz, axis=1, kind="stable")[:, :size]  # the non-zeros first
        x = np.take_along_axis(X, S, axis=1)
        G = self.gram[self._rows(len(X))[:, None], S]  # (B, size, K)
        return Aty - np.matmul(x[:, None, :], G)[:, 0]

    def take(self, idx: np.ndarray) -> BlockOperator:
        """The operator of a subset of the pixels (no copy of the matrices)."""
        if not self.batched:
            return self
        B = len(self.A) if self.cols is None else len(self.cols)
        return BlockOperator(self.A, self.grid, self.gram, self._rows(B)[idx], self.cols)
