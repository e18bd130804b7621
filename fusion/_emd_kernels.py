"""numba kernels behind ``fusion.emd`` and ``fusion.eitf`` (private: call the numpy API instead).

Every kernel is ``cache=True`` so the compile (a few seconds) is paid once per machine, not per process.
``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python; the tests compare both on small inputs.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def find_extrema(x, imax, imin):
    """Local maxima and minima of ``x`` into ``imax`` / ``imin``; returns their counts.

    A flat run entered by a rise and left by a fall (or the reverse) is one extremum at its middle, as in
    Rilling's EMD code; without this, quantised sensor data (equal neighbours) would lose extrema. Runs
    touching either end of the signal are not extrema. ``imax`` and ``imin`` need room for len(x) - 1
    entries (the strict pass keeps its marks in ``imax`` and writes one past the last extremum).
    """
    n = x.shape[0]
    # Without equal neighbours every extremum is strict: a vectorised pass marks them in imax (1 for a
    # maximum, 2 for a minimum), a second one gathers them, both without branches (on noise, the
    # rise-or-fall branches of the plateau walk are mispredicted about every other sample).
    flat = n >= 2 and x[0] == x[1]
    for i in range(1, n - 1):
        a = x[i - 1]
        b = x[i]
        c = x[i + 1]
        imax[i] = ((b > a) & (b > c)) | (((b < a) & (b < c)) << 1)
        flat |= b == c
    if flat:
        return _find_extrema_flat(x, imax, imin)
    nmax = 0
    nmin = 0
    for i in range(1, n - 1):
        mark = imax[i]  # read before it is overwritten: nmax < i
        imax[nmax] = i
        imin[nmin] = i
        nmax += mark & 1
        nmin += mark >> 1
    return nmax, nmin


@njit(cache=True, error_model="numpy")
def _find_extrema_flat(x, imax, imin):
    """``find_extrema`` for signals with equal neighbours."""
    n = x.shape[0]
    nmax = 0
    nmin = 0
    i = 1
    while i < n - 1:
        if x[i] == x[i - 1]:  # only a flat start reaches here: no rise or fall into it
            i += 1
            continue
        j = i
        while j + 1 < n and x[j + 1] == x[i]:
            j += 1
        if j + 1 >= n:
            break
        rising = x[i] > x[i - 1]
        falling = x[j + 1] < x[j]
        if rising and falling:
            imax[nmax] = (i + j) // 2
            nmax += 1
        elif not rising and not falling:
            imin[nmin] = (i + j) // 2
            nmin += 1
        i = j + 1
    return nmax, nmin


@njit(cache=True, error_model="numpy")
def _reversed_into(a, lo, hi, extra, extra_first, out):
    """a[lo:hi] reversed into ``out``, with ``extra`` put in front (or at the back) when >= 0; returns
    how many entries were written."""
    lo = max(lo, 0)
    hi = min(hi, a.shape[0])
    k = 0
    if extra >= 0 and extra_first:
        out[0] = extra
        k = 1
    for i in range(hi - 1, lo - 1, -1):
        out[k] = a[i]
        k += 1
    if extra >= 0 and not extra_first:
        out[k] = extra
        k += 1
    return k


@njit(cache=True, error_model="numpy")
def _padded_into(x, left, nl, sym_left, inner, right, nr, sym_right, t, v):
    """Positions ``t`` and values ``v``: ``left[:nl]`` mirrored about ``sym_left``, then ``inner``, then
    ``right[:nr]`` mirrored about ``sym_right``; returns how many."""
    ni = inner.shape[0]
    for k in range(nl):
        t[k] = 2 * sym_left - left[k]
        v[k] = x[left[k]]
    for k in range(ni):
        t[nl + k] = inner[k]
        v[nl + k] = x[inner[k]]
    for k in range(nr):
        t[nl + ni + k] = 2 * sym_right - right[k]
        v[nl + ni + k] = x[right[k]]
    return nl + ni + nr


@njit(cache=True, error_model="numpy")
def mirror_into(x, imax, imin, nbsym, ends, tmax, vmax, tmin, vmin):
    """``mirror_extrema`` into preallocated arrays: ``ends`` (4 x nbsym + 1 integers) holds the mirrored
    index lists, ``tmax`` ... ``vmin`` (len(imax) + len(imin) + 2 nbsym + 2 at least) the padded points.
    Returns how many padded maxima and minima were written."""
    lx = x.shape[0] - 1
    nmax = imax.shape[0]
    nmin = imin.shape[0]
    lmax = ends[0]
    lmin = ends[1]
    rmax = ends[2]
    rmin = ends[3]
    # Index lists nearest-first as in Rilling's boundary_conditions_emd.m; -1: no end sample added.
    if imax[0] < imin[0]:
        if x[0] > x[imin[0]]:
            nlmax = _reversed_into(imax, 1, nbsym + 1, -1, False, lmax)
            nlmin = _reversed_into(imin, 0, nbsym, -1, False, lmin)
            lsym = imax[0]
        else:
            nlmax = _reversed_into(imax, 0, nbsym, -1, False, lmax)
            nlmin = _reversed_into(imin, 0, nbsym - 1, 0, False, lmin)
            lsym = 0
    else:
        if x[0] < x[imax[0]]:
            nlmax = _reversed_into(imax, 0, nbsym, -1, False, lmax)
            nlmin = _reversed_into(imin, 1, nbsym + 1, -1, False, lmin)
            lsym = imin[0]
        else:
            nlmax = _reversed_into(imax, 0, nbsym - 1, 0, False, lmax)
            nlmin = _reversed_into(imin, 0, nbsym, -1, False, lmin)
            lsym = 0
    if imax[nmax - 1] < imin[nmin - 1]:
        if x[lx] < x[imax[nmax - 1]]:
            nrmax = _reversed_into(imax, nmax - nbsym, nmax, -1, False, rmax)
            nrmin = _reversed_into(imin, nmin - nbsym - 1, nmin - 1, -1, False, rmin)
            rsym = imin[nmin - 1]
        else:
            nrmax = _reversed_into(imax, nmax - nbsym + 1, nmax, lx, True, rmax)
            nrmin = _reversed_into(imin, nmin - nbsym, nmin, -1, False, rmin)
            rsym = lx
    else:
        if x[lx] > x[imin[nmin - 1]]:
            nrmax = _reversed_into(imax, nmax - nbsym - 1, nmax - 1, -1, False, rmax)
            nrmin = _reversed_into(imin, nmin - nbsym, nmin, -1, False, rmin)
            rsym = imax[nmax - 1]
        else:
            nrmax = _reversed_into(imax, nmax - nbsym, nmax, -1, False, rmax)
            nrmin = _reversed_into(imin, nmin - nbsym + 1, nmin, lx, True, rmin)
            rsym = lx
    if 2 * lsym - lmin[0] > 0 or 2 * lsym - lmax[0] > 0:  # mirrored points fall short of the start
        if lsym == imax[0]:
            nlmax = _reversed_into(imax, 0, nbsym, -1, False, lmax)
        else:
            nlmin = _reversed_into(imin, 0, nbsym, -1, False, lmin)
        lsym = 0
    if 2 * rsym - rmin[nrmin - 1] < lx or 2 * rsym - rmax[nrmax - 1] < lx:  # ... or of the end
        if rsym == imax[nmax - 1]:
            nrmax = _reversed_into(imax, nmax - nbsym, nmax, -1, False, rmax)
        else:
            nrmin = _reversed_into(imin, nmin - nbsym, nmin, -1, False, rmin)
        rsym = lx
    cmax = _padded_into(x, lmax, nlmax, lsym, imax, rmax, nrmax, rsym, tmax, vmax)
    cmin = _padded_into(x, lmin, nlmin, lsym, imin, rmin, nrmin, rsym, tmin, vmin)
    return cmax, cmin


@njit(cache=True, error_model="numpy")
def mirror_extrema(x, imax, imin, nbsym):
    """Rilling's boundary condition: ``nbsym`` extrema mirrored beyond each end of the signal.

    ``imax`` and ``imin`` need at least two entries each. The mirror axis is the extremum nearest the
    end, or the end sample itself when the signal goes past that extremum; the end sample then joins
    the envelope it belongs to. If the mirrored points would not reach past the end, the axis moves to
    the end sample. Returns positions (samples, ascending) and values of the padded maxima and minima.
    """
    cap = imax.shape[0] + imin.shape[0] + 2 * nbsym + 2
    ends = np.empty((4, nbsym + 1), dtype=np.int64)
    tmax = np.empty(cap)
    vmax = np.empty(cap)
    tmin = np.empty(cap)
    vmin = np.empty(cap)
    cmax, cmin = mirror_into(x, imax, imin, nbsym, ends, tmax, vmax, tmin, vmin)
    return tmax[:cmax], vmax[:cmax], tmin[:cmin], vmin[:cmin]


@njit(cache=True, error_model="numpy")
def spline_on_grid(tk, yk, out):
    """Not-a-knot cubic spline through (``tk``, ``yk``) evaluated at 0, 1, ..., len(out) - 1.

    ``tk`` is strictly ascending and spans the grid. Not-a-knot (third derivative continuous at the
    second and the last-but-one knot) is what SciPy's ``CubicSpline`` and ``splrep`` use, so envelopes
    match the reference libraries.
    """
    spline_into(tk, yk, tk.shape[0], out, np.empty((5, tk.shape[0])))


@njit(cache=True, error_model="numpy")
def spline_into(tk, yk, m, out, work):
    """``spline_on_grid`` through the first ``m`` knots, with ``work`` (5 x m or more) as scratch."""
    n = out.shape[0]
    if m == 2:
        for i in range(n):
            out[i] = yk[0] + (yk[1] - yk[0]) * (i - tk[0]) / (tk[1] - tk[0])
        return
    if m == 3:  # not-a-knot through three points is the parabola
        h0 = tk[1] - tk[0]
        h1 = tk[2] - tk[1]
        s0 = (yk[1] - yk[0]) / h0
        c2 = ((yk[2] - yk[1]) / h1 - s0) / (h0 + h1)
        for i in range(n):
            out[i] = yk[0] + (i - tk[0]) * (s0 + c2 * (i - tk[1]))
        return
    h, slope, dia, rhs, mm = work[0], work[1], work[2], work[3], work[4]
    sup0 = _first_row(tk, yk, m, h, slope, dia, rhs)
    for k in range(1, m - 2):
        _eliminate(h, slope, dia, rhs, k, m, sup0)
    mm[m - 2] = rhs[m - 3] / dia[m - 3]
    for k in range(m - 4, -1, -1):
        _substitute(h, dia, rhs, mm, k, sup0)
    _end_curvatures(h, mm, m)
    _evaluate(tk, yk, m, h, mm, out)


# The not-a-knot spline through m >= 4 knots in steps, so that the two envelopes' solves can run
# interleaved (``sift_pass``): each Thomas solve is one chain of dependent divisions, and two side by side
# take about the time of one. Unknowns are the second derivatives M[1..m-2]; M[0] and M[m-1] follow from
# the not-a-knot conditions, which are folded into the first and last rows to keep the system
# tridiagonal. Row k (knot k + 1) is h[k] M[k] + 2 (h[k] + h[k + 1]) M[k + 1] + h[k + 1] M[k + 2] =
# 6 (slope[k + 1] - slope[k]), but for the first and the last; ``dia`` and ``rhs`` are eliminated as
# the rows are built.


@njit(cache=True, error_model="numpy")
def _first_row(tk, yk, m, h, slope, dia, rhs):
    """Spacings, slopes and the first row; returns that row's super-diagonal entry (the other rows'
    are spacings)."""
    for k in range(m - 1):
        h[k] = tk[k + 1] - tk[k]
        slope[k] = (yk[k + 1] - yk[k]) / h[k]
    a = h[0]
    b = h[1]
    dia[0] = (a + b) * (a + 2.0 * b) / b
    rhs[0] = 6.0 * (slope[1] - slope[0])
    return (b * b - a * a) / b


@njit(cache=True, error_model="numpy")
def _eliminate(h, slope, dia, rhs, k, m, sup0):
    """Forward elimination of row k, 1 <= k <= m - 3 (the last row: k = m - 3)."""
    sub = h[k]
    d = 2.0 * (h[k] + h[k + 1])
    if k == m - 3:
        a = h[m - 3]
        b = h[m - 2]
        sub = (a * a - b * b) / a
        d = (a + b) * (2.0 * a + b) / a
    f = sub / dia[k - 1]
    dia[k] = d - f * (sup0 if k == 1 else h[k])
    rhs[k] = 6.0 * (slope[k + 1] - slope[k]) - f * rhs[k - 1]


@njit(cache=True, error_model="numpy")
def _substitute(h, dia, rhs, mm, k, sup0):
    """Back substitution of row k: M[k + 1] from M[k + 2]."""
    mm[k + 1] = (rhs[k] - (sup0 if k == 0 else h[k + 1]) * mm[k + 2]) / dia[k]


@njit(cache=True, error_model="numpy")
def _end_curvatures(h, mm, m):
    """M[0] and M[m - 1] by the not-a-knot conditions."""
    mm[0] = ((h[0] + h[1]) * mm[1] - h[0] * mm[2]) / h[1]
    mm[m - 1] = ((h[m - 2] + h[m - 3]) * mm[m - 2] - h[m - 2] * mm[m - 3]) / h[m - 3]


@njit(cache=True, error_model="numpy")
def _segment(tk, m, seg, n):
    """The grid samples (first, end) of segment ``seg``: a sample belongs to the first segment whose
    right knot is at or after it, the last segment takes the rest."""
    first = 0 if seg == 0 else min(max(int(np.floor(tk[seg])) + 1, 0), n)
    end = n if seg == m - 2 else min(max(int(np.floor(tk[seg + 1])) + 1, first), n)
    return first, end


@njit(cache=True, error_model="numpy")
def _coefficients(tk, yk, h, mm, seg):
    """What the spline on segment ``seg`` needs, for ``_cubic``."""
    hs = h[seg]
    m0 = mm[seg]
    m1 = mm[seg + 1]
    c0 = yk[seg] / hs - m0 * hs / 6.0
    c1 = yk[seg + 1] / hs - m1 * hs / 6.0
    return tk[seg], tk[seg + 1], 6.0 * hs, m0, m1, c0, c1


@njit(cache=True, error_model="numpy")
def _cubic(c, j):
    """The spline at grid sample ``j`` of the segment with ``_coefficients`` ``c``."""
    left, right, h6, m0, m1, c0, c1 = c
    t = float(j)
    u = right - t
    v = t - left
    return (m0 * u * u * u + m1 * v * v * v) / h6 + c0 * u + c1 * v


@njit(cache=True, error_model="numpy")
def _evaluate(tk, yk, m, h, mm, out):
    """The spline with spacings ``h`` and second derivatives ``mm`` on the grid ``out``."""
    for seg in range(m - 1):
        first, end = _segment(tk, m, seg, out.shape[0])
        c = _coefficients(tk, yk, h, mm, seg)
        for j in range(first, end):
            out[j] = _cubic(c, j)


@njit(cache=True, error_model="numpy", inline="always")
def _coefficients_into(yk, h, mm, m, c0, c1):
    """``_coefficients``' c0 and c1 of every segment, in one loop: there the four divisions of a segment
    run four segments at a time (one segment at a time they are most of a short segment's cost)."""
    for seg in range(m - 1):
        hs = h[seg]
        c0[seg] = yk[seg] / hs - mm[seg] * hs / 6.0
        c1[seg] = yk[seg + 1] / hs - mm[seg + 1] * hs / 6.0


@njit(cache=True, error_model="numpy")
def _evaluate_blocks(tk, yk, m, h, mm, out, n, c0, c1):
    """``_evaluate`` on the grid 0 .. n - 1, each segment in whole blocks of four samples; ``out`` needs
    n + 3 entries, ``c0`` and ``c1`` the segments' ``_coefficients_into``.

    A segment spans a few samples only (about three in the first IMF), too few for the compiler's
    vector loop, which then runs one sample at a time. Rounded up to four, the loop is all vector
    blocks (same operations per sample, so the same bits). The samples a segment writes past its end
    belong to the segments after it, which are written later and overwrite them (the last one's go to
    the three spare entries). The loop index counts from 0 on a view so that the compiler knows it is
    not negative: with numba's wraparound for negative indices, it would scatter the stores.
    A segment's end is the next one's first sample (the knots ascend), so each knot is rounded once."""
    first = 0
    for seg in range(m - 1):
        end = n if seg == m - 2 else min(max(int(np.floor(tk[seg + 1])) + 1, first), n)
        c = (tk[seg], tk[seg + 1], 6.0 * h[seg], mm[seg], mm[seg + 1], c0[seg], c1[seg])
        block = out[first:]
        for k in range((end - first + 3) & -4):
            block[k] = _cubic(c, first + k)
        first = end


@njit(cache=True, error_model="numpy")
def sift_pass(h, nmax, nmin, imax, imin, nbsym, ends, tmax, vmax, tmin, vmin, wmax, wmin, upper):
    """One sifting pass: the mean of the upper and lower envelopes of ``h`` subtracted from ``h``.

    ``imax`` / ``imin`` hold the ``nmax`` maxima and ``nmin`` minima of ``h`` (two of each at least);
    the rest are work arrays (``mirror_into``; ``wmax``, ``wmin`` 5 x as long as ``tmax`` and 3 longer
    than ``h`` at least; ``upper`` 3 longer than ``h``: ``_evaluate_blocks``). Returns the sums of the
    squared mean and of the squared new ``h`` (the sifting stop criterion's), added up sample by sample
    as before: the update is a loop of its own, so that the envelopes' loops stay free of those sums
    and the compiler vectorises them.
    """
    n = h.shape[0]
    ma, mb = mirror_into(h, imax[:nmax], imin[:nmin], nbsym, ends, tmax, vmax, tmin, vmin)
    # Each envelope has two extrema and at least one mirrored point each side: 4 knots or more.
    ha, sla, da, ra, mma = wmax[0], wmax[1], wmax[2], wmax[3], wmax[4]
    hb, slb, db, rb, mmb = wmin[0], wmin[1], wmin[2], wmin[3], wmin[4]
    sa = _first_row(tmax, vmax, ma, ha, sla, da, ra)
    sb = _first_row(tmin, vmin, mb, hb, slb, db, rb)
    for k in range(1, max(ma, mb) - 2):
        if k < ma - 2:
            _eliminate(ha, sla, da, ra, k, ma, sa)
        if k < mb - 2:
            _eliminate(hb, slb, db, rb, k, mb, sb)
    mma[ma - 2] = ra[ma - 3] / da[ma - 3]
    mmb[mb - 2] = rb[mb - 3] / db[mb - 3]
    for j in range(max(ma, mb) - 3):
        if j < ma - 3:
            _substitute(ha, da, ra, mma, ma - 4 - j, sa)
        if j < mb - 3:
            _substitute(hb, db, rb, mmb, mb - 4 - j, sb)
    _end_curvatures(ha, mma, ma)
    _end_curvatures(hb, mmb, mb)
    _coefficients_into(vmax, ha, mma, ma, da, ra)  # the solve's rows are free again
    _coefficients_into(vmin, hb, mmb, mb, db, rb)
    _evaluate_blocks(tmax, vmax, ma, ha, mma, upper, n, da, ra)
    lower = slb[:n + 3]  # the slopes are free again
    _evaluate_blocks(tmin, vmin, mb, hb, mmb, lower, n, db, rb)
    num = 0.0
    den = 0.0
    for j in range(n):
        mean = 0.5 * (upper[j] + lower[j])
        h[j] -= mean
        num += mean * mean
        den += h[j] * h[j]
    return num, den


@njit(cache=True, error_model="numpy")
def emd(x, max_imfs, sd_thresh, max_iters, energy_thresh, sift_thresh, nbsym):
    """EMD of ``x``: rows are the IMFs, then the residue (``x`` minus their sum).

    Sifting of one IMF stops when the Cauchy-type criterion sum(m^2) / sum(h^2) < ``sd_thresh`` (m the
    envelope mean just removed, h the new proto-IMF) or after ``max_iters`` passes. The decomposition
    stops when the remainder lacks two maxima or two minima, after ``max_imfs`` IMFs (0: no limit), when
    the remainder's energy is ``energy_thresh`` dB below the input's, or when sum |remainder| <
    ``sift_thresh``. These are the rules and defaults of the ``emd`` package's ``sift``.
    """
    n = x.shape[0]
    imfs, count = emd_into(x, max_imfs, sd_thresh, max_iters, energy_thresh, sift_thresh, nbsym,
                           emd_work(n, nbsym))
    out = np.empty((count + 1, n))
    out[:count] = imfs[:count]
    residue_into(x, imfs, count, out[count])
    return out


@njit(cache=True, error_model="numpy")
def emd_work(n, nbsym):
    """The work arrays of ``emd_into`` for signals of ``n`` samples: extrema, mirrored points, spline
    scratch, the proto-IMF, the remainder and room for eight IMFs. Made once, they serve any number of
    decompositions of that length (the EITF's channels of a window)."""
    cap = n + 2 * nbsym + 2  # extrema of both kinds plus the mirrored ones, at most
    return (np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64),  # maxima, minima
            np.empty((4, nbsym + 1), dtype=np.int64),  # mirrored index lists
            np.empty(cap), np.empty(cap), np.empty(cap), np.empty(cap),  # padded maxima and minima
            np.empty((5, max(cap, n + 3))), np.empty((5, max(cap, n + 3))),  # the two splines' scratch
            np.empty(n + 3), np.empty(n), np.empty(n), np.empty((8, n)))  # upper envelope, h, remainder, IMFs


@njit(cache=True, error_model="numpy")
def emd_into(x, max_imfs, sd_thresh, max_iters, energy_thresh, sift_thresh, nbsym, work):
    """``emd``'s IMFs of ``x`` with the arrays of ``emd_work``: returns (IMFs in the first ``count``
    rows, ``count``); the array is the work's own unless more than its rows were needed."""
    n = x.shape[0]
    imax, imin, ends, tmax, vmax, tmin, vmin, wmax, wmin, upper, h, rem, imfs = work
    rows = imfs.shape[0]
    count = 0
    rem[:] = x
    energy_x = 0.0
    for i in range(n):
        energy_x += x[i] * x[i]
    nmax, nmin = find_extrema(rem, imax, imin)
    going = nmax >= 2 and nmin >= 2
    while going:
        h[:] = rem
        for it in range(max_iters):
            if it > 0:  # the first pass sifts rem, whose extrema were just found
                nmax, nmin = find_extrema(h, imax, imin)
            if nmax < 2 or nmin < 2:  # no envelopes: h is a trend
                going = False
                break
            num, den = sift_pass(h, nmax, nmin, imax, imin, nbsym, ends, tmax, vmax, tmin, vmin, wmax, wmin,
                                 upper)
            if num < sd_thresh * den:
                break
        if count == rows:
            grown = np.empty((2 * rows, n))
            grown[:rows] = imfs
            imfs = grown
            rows *= 2
        imfs[count] = h
        count += 1
        energy_r = 0.0
        abs_r = 0.0
        for i in range(n):
            rem[i] -= h[i]
            energy_r += rem[i] * rem[i]
            abs_r += abs(rem[i])
        if max_imfs > 0 and count >= max_imfs:
            break
        nmax, nmin = find_extrema(rem, imax, imin)
        if nmax < 2 or nmin < 2 or abs_r < sift_thresh:
            break
        if energy_r > 0.0 and 20.0 * (np.log10(energy_x) - np.log10(energy_r)) > energy_thresh:
            break
    return imfs, count


@njit(cache=True, error_model="numpy")
def residue_into(x, imfs, count, out):
    """The residue ``x`` minus the first ``count`` IMFs into ``out``: exactly what they leave, so the
    decomposition's rows sum back to ``x``."""
    for i in range(x.shape[0]):
        acc = x[i]
        for k in range(count):
            acc -= imfs[k, i]
        out[i] = acc


@njit(cache=True, error_model="numpy")
def interval_shrink(d, th):
    """Eq. (18) of the paper: each run of one sign in the IMF ``d`` is shrunk by its extremum.

    A run whose largest magnitude e is below ``th`` becomes zero; otherwise the whole run is scaled by
    g(e) / e, g the thresholding function of eq. (17), so the extremum goes to exactly g(e) and the
    run still starts and ends at zero.
    """
    out = np.zeros(d.shape[0])
    interval_shrink_add(d, th, out)
    return out


@njit(cache=True, error_model="numpy")
def interval_shrink_add(d, th, out):
    """``interval_shrink(d, th)`` added into ``out`` (the EITF's reconstruction sums the shrunk IMFs)."""
    n = d.shape[0]
    if th <= 0.0:
        for k in range(n):
            out[k] += d[k]
        return
    i = 0
    while i < n:
        if d[i] == 0.0:
            i += 1
            continue
        positive = d[i] > 0.0
        j = i
        peak = 0.0
        while j < n and d[j] != 0.0 and (d[j] > 0.0) == positive:
            if abs(d[j]) > abs(peak):
                peak = d[j]
            j += 1
        if abs(peak) >= th:
            gain = sigmoid_shrink(peak, th) / peak
            for k in range(i, j):
                out[k] += d[k] * gain
        i = j


@njit(cache=True, error_model="numpy")
def sigmoid_shrink(v, th):
    """Eq. (17) for one value: zero inside (-th, th), a smooth curve from zero at +-th to identity."""
    if v >= th:
        return (v - th) - (2.0 / (1.0 + np.exp((v - th) / th)) - 1.0) * th
    if v <= -th:
        return (v + th) - (2.0 / (1.0 + np.exp((v + th) / th)) - 1.0) * th
    return 0.0
