"""numba kernels of the capture layer: MCAP message records laid out many at a time, and the protobuf
wire bytes of the fixed-layout messages (``navhil.Imu``, ``navhil.Heading``, the GPS fixes and the
navigation solutions' fix, pose and transform) built from columns.

Every kernel writes into a preallocated ``uint8`` buffer and returns where it stopped; the callers
(``mcap_records``, ``codecs``) own the rules of when to stop (a chunk's size and span) and what the
fields are. A double is given as its 8 little-endian bytes (``float64`` columns viewed as ``uint8``),
so a kernel copies bits and never rounds.
"""

from __future__ import annotations

import numba
import numpy as np

OP_MESSAGE = 0x05
MESSAGE_HEAD = 31  # opcode, record length, channel, sequence, log time, publish time



@numba.njit(cache=True, inline="always")
def _le(out, p, value, width):  # pragma: no cover - compiled
    """``value`` (unsigned) as ``width`` little-endian bytes at ``out[p]``."""
    for b in range(width):
        out[p + b] = (value >> np.uint64(8 * b)) & np.uint64(0xFF)
    return p + width


@numba.njit(cache=True)
def messages(cids, logs, pubs, seqs, blob, starts, ends, size, n, c0, c1, limit, has_cut, cut_span, out,
             offsets, closes):  # pragma: no cover - compiled
    """MCAP message records of the messages (channel ``cids``, log and publish times, sequence, data
    ``blob[starts[j]:ends[j]]``) laid out in ``out``, the first into a chunk that holds ``size`` bytes
    of records and ``n`` messages spanning log times ``c0``..``c1`` (unsigned, as MCAP's);
    ``offsets[j]`` gets each one's offset in its chunk. A chunk is closed before a message that would
    make its span exceed ``cut_span`` (when ``has_cut``) and after one that takes its records past
    ``limit`` bytes: row r of ``closes`` says where (messages in it end, bytes of ``out`` end, then its
    size, messages, c0, c1). Returns (closes, size, n, c0, c1, bytes used) of the chunk left open."""
    at = 0
    r = 0
    for i in range(cids.shape[0]):
        log = logs[i]
        if n:
            lo = log if log < c0 else c0
            hi = log if log > c1 else c1
            if has_cut and hi - lo > cut_span:
                closes[r, 0], closes[r, 1], closes[r, 2], closes[r, 3] = i, at, size, n
                closes[r, 4], closes[r, 5] = c0, c1
                r += 1
                size = 0
                n = 0
                c0 = c1 = log
            else:
                c0, c1 = lo, hi
        else:
            c0 = c1 = log
        a = starts[i]
        length = ends[i] - a
        offsets[i] = size
        out[at] = OP_MESSAGE
        at = _le(out, at + 1, np.uint64(22 + length), 8)
        at = _le(out, at, np.uint64(cids[i]), 2)
        at = _le(out, at, np.uint64(seqs[i]), 4)
        at = _le(out, at, log, 8)
        at = _le(out, at, pubs[i], 8)
        for q in range(length):
            out[at + q] = blob[a + q]
        at += length
        size += MESSAGE_HEAD + length
        n += 1
        if size > limit:
            closes[r, 0], closes[r, 1], closes[r, 2], closes[r, 3] = i + 1, at, size, n
            closes[r, 4], closes[r, 5] = c0, c1
            r += 1
            size = 0
            n = 0
    return r, size, n, c0, c1, at


# error codes of ``chunk_messages``
SCAN_OK, SCAN_CUT_SHORT, SCAN_PAST_END, SCAN_SHORT_MESSAGE, SCAN_UNKNOWN = 0, 1, 2, 3, 4


@numba.njit(cache=True)
def chunk_messages(records, wanted, chans, logs, pubs, starts, ends, others):  # pragma: no cover - compiled
    """The records of a decompressed chunk walked: of each message whose channel is ``wanted[channel]``
    its channel, log and publish time and where its data starts and ends, in order, into ``chans``,
    ``logs``, ``pubs``, ``starts``, ``ends``; each schema and channel record (opcode, body start, end)
    into ``others`` for the caller to check. Stops at the first record that does not fit: returns
    (messages, others, error code ``SCAN_*``, offset of the record at fault)."""
    pos = 0
    size = records.shape[0]
    n = 0
    k = 0
    while pos < size:
        if pos + 9 > size:
            return n, k, SCAN_CUT_SHORT, pos
        op = records[pos]
        length = np.uint64(0)
        for b in range(8):
            length |= np.uint64(records[pos + 1 + b]) << np.uint64(8 * b)
        body = pos + 9
        if length > np.uint64(size - body):
            return n, k, SCAN_PAST_END, pos
        end = body + np.int64(length)
        if op == OP_MESSAGE:
            if end - body < MESSAGE_HEAD - 9:
                return n, k, SCAN_SHORT_MESSAGE, pos
            channel = np.int64(records[body]) | (np.int64(records[body + 1]) << 8)
            if wanted[channel]:
                log = np.uint64(0)
                pub = np.uint64(0)
                for b in range(8):
                    log |= np.uint64(records[body + 6 + b]) << np.uint64(8 * b)
                    pub |= np.uint64(records[body + 14 + b]) << np.uint64(8 * b)
                chans[n], logs[n], pubs[n], starts[n], ends[n] = channel, log, pub, body + 22, end
                n += 1
        elif op == 3 or op == 4:
            others[k, 0], others[k, 1], others[k, 2] = op, body, end
            k += 1
        elif op < 1 or op > 15:
            return n, k, SCAN_UNKNOWN, pos
        pos = end
    return n, k, SCAN_OK, pos


# -- protobuf wire format ---------------------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _varint(out, p, v):  # pragma: no cover - compiled
    v = np.uint64(v)
    while v >= np.uint64(0x80):
        out[p] = (v & np.uint64(0x7F)) | np.uint64(0x80)
        v >>= np.uint64(7)
        p += 1
    out[p] = v
    return p + 1


@numba.njit(cache=True, inline="always")
def _field(out, p, tag, v):  # pragma: no cover - compiled
    """A varint field (or a length, for ``tag`` of a length-delimited one) at ``out[p]``."""
    out[p] = tag
    return _varint(out, p + 1, v)


@numba.njit(cache=True, inline="always")
def _varint_len(v):  # pragma: no cover - compiled
    v = np.uint64(v)
    n = 1
    while v >= np.uint64(0x80):
        v >>= np.uint64(7)
        n += 1
    return n


@numba.njit(cache=True, inline="always")
def _nonzero(bits, j, c):  # pragma: no cover - compiled
    """Whether the double whose bytes are ``bits[j, c]`` is not +0.0 (proto3 leaves +0.0 out)."""
    for b in range(8):
        if bits[j, c, b]:
            return True
    return False


@numba.njit(cache=True, inline="always")
def _double(out, p, tag, bits, j, c):  # pragma: no cover - compiled
    out[p] = tag
    for b in range(8):
        out[p + 1 + b] = bits[j, c, b]
    return p + 9


@numba.njit(cache=True, inline="always")
def _copy(out, p, src):  # pragma: no cover - compiled
    for b in range(src.shape[0]):
        out[p + b] = src[b]
    return p + src.shape[0]


@numba.njit(cache=True, inline="always")
def _timestamp(out, p, t_ns):  # pragma: no cover - compiled
    """Field 1, a ``google.protobuf.Timestamp`` of POSIX ns ``t_ns`` (>= 0)."""
    return _timestamp_as(out, p, 0x0A, t_ns)


@numba.njit(cache=True, inline="always")
def _timestamp_as(out, p, tag, t_ns):  # pragma: no cover - compiled
    """A ``google.protobuf.Timestamp`` field of tag ``tag``, POSIX ns ``t_ns`` (>= 0)."""
    sec = t_ns // 1_000_000_000
    nanos = t_ns - sec * 1_000_000_000
    body = 0
    if sec:
        body += 1 + _varint_len(sec)
    if nanos:
        body += 1 + _varint_len(nanos)
    p = _field(out, p, tag, body)
    if sec:
        p = _field(out, p, 0x08, sec)
    if nanos:
        p = _field(out, p, 0x10, nanos)
    return p


@numba.njit(cache=True, inline="always")
def _vector(out, p, tag, bits, j):  # pragma: no cover - compiled
    """A ``Vector3`` submessage (always present) of the three doubles ``bits[j, 0:3]``."""
    body = 0
    for c in range(3):
        if _nonzero(bits, j, c):
            body += 9
    out[p] = tag
    out[p + 1] = body
    p += 2
    for c in range(3):
        if _nonzero(bits, j, c):
            p = _double(out, p, 0x09 + 8 * c, bits, j, c)
    return p


@numba.njit(cache=True, inline="always")
def _imu(out, p, t_ns, names, accel, gyro, has_temp, temp, status, has_seq, seq, has_tdev, tdev,
         j):  # pragma: no cover - compiled
    """``navhil.Imu`` of row ``j`` at ``out[p]``; returns the end."""
    p = _timestamp(out, p, t_ns)
    p = _copy(out, p, names)
    p = _vector(out, p, 0x22, accel, j)
    p = _vector(out, p, 0x2A, gyro, j)
    if has_temp:
        p = _double(out, p, 0x31, temp, j, 0)
    if status:
        p = _field(out, p, 0x38, status)
    if has_seq:
        p = _field(out, p, 0x40, seq)
    if has_tdev:
        p = _double(out, p, 0x49, tdev, j, 0)
    return p


@numba.njit(cache=True)
def imu_messages(t_ns, names, accel, gyro, has_temp, temp, status, has_seq, seq, has_tdev, tdev, out,
                 ends):  # pragma: no cover - compiled
    """``navhil.Imu`` of each row (``names``: the device and kind fields' bytes, the same for all;
    doubles as bytes, ``(n, 3, 8)`` for the vectors, ``(n, 1, 8)`` for scalars; ``status`` in uint32's
    range) into ``out``, the end of each in ``ends``; returns the bytes used."""
    p = 0
    for j in range(t_ns.shape[0]):
        p = _imu(out, p, t_ns[j], names, accel, gyro, has_temp[j], temp, status[j], has_seq[j], seq[j],
                 has_tdev[j], tdev, j)
        ends[j] = p
    return p


@numba.njit(cache=True)
def imu_message(out, t_ns, names, ax, ay, az, gx, gy, gz, has_temp, temp, status, has_seq, seq, has_tdev,
                tdev):  # pragma: no cover - compiled
    """One ``navhil.Imu`` (the row ``imu_messages`` writes) from its values; returns its length."""
    values = np.empty(8)
    values[0], values[1], values[2], values[3], values[4], values[5] = ax, ay, az, gx, gy, gz
    values[6], values[7] = temp, tdev
    bits = values.view(np.uint8).reshape(1, 8, 8)
    return _imu(out, 0, t_ns, names, bits[:, 0:3], bits[:, 3:6], has_temp, bits[:, 6:7], status, has_seq, seq,
                has_tdev, bits[:, 7:8], 0)


@numba.njit(cache=True, inline="always")
def _heading(out, p, t_ns, names, heading, true_north, has_dev, dev, has_var, var, j):  # pragma: no cover
    """``navhil.Heading`` of row ``j`` at ``out[p]``; returns the end."""
    p = _timestamp(out, p, t_ns)
    p = _copy(out, p, names)
    if _nonzero(heading, j, 0):
        p = _double(out, p, 0x21, heading, j, 0)
    if true_north:
        out[p] = 0x28
        out[p + 1] = 1
        p += 2
    if has_dev:
        p = _double(out, p, 0x31, dev, j, 0)
    if has_var:
        p = _double(out, p, 0x39, var, j, 0)
    return p


@numba.njit(cache=True)
def heading_messages(t_ns, names, heading, true_north, has_dev, dev, has_var, var, out,
                     ends):  # pragma: no cover - compiled
    """``navhil.Heading`` of each row, as ``imu_messages`` does for ``navhil.Imu``."""
    p = 0
    for j in range(t_ns.shape[0]):
        p = _heading(out, p, t_ns[j], names, heading, true_north[j], has_dev[j], dev, has_var[j], var, j)
        ends[j] = p
    return p


@numba.njit(cache=True)
def heading_message(out, t_ns, names, heading, true_north, has_dev, dev, has_var,
                    var):  # pragma: no cover - compiled
    """One ``navhil.Heading`` (the row ``heading_messages`` writes) from its values; returns its length."""
    values = np.empty(3)
    values[0], values[1], values[2] = heading, dev, var
    bits = values.view(np.uint8).reshape(1, 3, 8)
    return _heading(out, 0, t_ns, names, bits[:, 0:1], true_north, has_dev, bits[:, 1:2], has_var,
                    bits[:, 2:3], 0)


@numba.njit(cache=True, inline="always")
def _doubles_body(bits, j, c0, k):  # pragma: no cover - compiled
    """The length of ``k`` implicit-presence doubles ``bits[j, c0:c0 + k]`` (+0.0 left out)."""
    body = 0
    for c in range(c0, c0 + k):
        if _nonzero(bits, j, c):
            body += 9
    return body


@numba.njit(cache=True, inline="always")
def _doubles(out, p, tag, bits, j, c0, k):  # pragma: no cover - compiled
    """A submessage of field ``tag`` (always present) holding the ``k`` doubles ``bits[j, c0:c0 + k]`` as
    its fields 1..k (``Vector3``, ``Quaternion``)."""
    out[p] = tag
    out[p + 1] = _doubles_body(bits, j, c0, k)
    p += 2
    for c in range(c0, c0 + k):
        if _nonzero(bits, j, c):
            p = _double(out, p, 0x09 + 8 * (c - c0), bits, j, c)
    return p


@numba.njit(cache=True, inline="always")
def _diagonal(out, p, values, j, ce, cn, cu):  # pragma: no cover - compiled
    """A ``LocationFix``'s diagonal ``position_covariance`` (east ``values[j, ce]``, north
    ``values[j, cn]``, up ``values[j, cu]``, the rest +0.0) and its type ``DIAGONAL_KNOWN``."""
    out[p] = 0x22
    out[p + 1] = 72
    p += 2
    for k in range(9):
        src = ce if k == 0 else (cn if k == 4 else (cu if k == 8 else -1))
        for b in range(8):
            out[p + b] = values[j, src, b] if src >= 0 else 0
        p += 8
    out[p] = 0x28
    out[p + 1] = 2  # DIAGONAL_KNOWN
    return p + 2


@numba.njit(cache=True, inline="always")
def _location_fix(out, p, t_ns, names, values, j, has_cov, ce, cn, cu, meta, m0, m1, has_track, ct, has_vel,
                  cv):  # pragma: no cover - compiled
    """One ``foxglove.LocationFix`` at ``out[p]``, its fields in protobuf's order: latitude, longitude,
    altitude (``values[j, 0:3]``, doubles as bytes), the diagonal covariance (``_diagonal`` of columns
    ``ce``, ``cn``, ``cu``) where ``has_cov``, the timestamp, ``names`` (the frame_id field's bytes), the
    metadata fields ``meta[m0:m1]``, heading ``values[j, ct]`` where ``has_track``, velocity
    ``values[j, cv:cv + 3]`` where ``has_vel``; returns the end."""
    for c in range(3):
        if _nonzero(values, j, c):
            p = _double(out, p, 0x09 + 8 * c, values, j, c)
    if has_cov:
        p = _diagonal(out, p, values, j, ce, cn, cu)
    p = _timestamp_as(out, p, 0x32, t_ns)
    p = _copy(out, p, names)
    for b in range(m0, m1):
        out[p] = meta[b]
        p += 1
    if has_track:
        p = _double(out, p, 0x51, values, j, ct)
    if has_vel:
        p = _doubles(out, p, 0x5A, values, j, cv, 3)
    return p


@numba.njit(cache=True)
def location_fixes(t_ns, names, values, has_cov, has_track, has_vel, meta, meta_ends, out,
                   ends):  # pragma: no cover - compiled
    """``foxglove.LocationFix`` of each row into ``out`` (the end of each in ``ends``; returns the bytes
    used), its fields in protobuf's order: latitude, longitude, altitude (``values[j, 0:3]``, doubles as
    bytes), the diagonal covariance ``values[j, 3:5]`` (east = north, up) where ``has_cov``, the
    timestamp, ``names`` (the frame_id field's bytes, the same for all), the metadata fields of row j
    (``meta[meta_ends[j - 1]:meta_ends[j]]``), heading ``values[j, 5]`` where ``has_track``, velocity
    ``values[j, 6:9]`` where ``has_vel``."""
    p = 0
    m0 = 0
    for j in range(t_ns.shape[0]):
        p = _location_fix(out, p, t_ns[j], names, values, j, has_cov[j], 3, 3, 4, meta, m0, meta_ends[j],
                          has_track[j], 5, has_vel[j], 6)
        m0 = meta_ends[j]
        ends[j] = p
    return p


# columns of ``solutions``' values: each a double, as bytes
(SOL_LAT_DEG, SOL_LON_DEG, SOL_HEIGHT, SOL_COV_E, SOL_COV_N, SOL_COV_U, SOL_HEADING, SOL_VEL, SOL_POS,
 SOL_QUAT) = 0, 1, 2, 3, 4, 5, 6, 7, 10, 13
SOL_VALUES = 17


@numba.njit(cache=True)
def solutions(t_ns, fix_names, meta, meta_ends, values, has_cov, child_names, out,
              ends):  # pragma: no cover - compiled
    """The three messages of each navigation solution, one after the other into ``out`` (the end of each
    in ``ends[j, 0:3]``; returns the bytes used): its ``foxglove.LocationFix`` (latitude, longitude,
    altitude, the diagonal covariance east, north, up where ``has_cov``, the timestamp, ``fix_names``
    (the frame_id field's bytes), its metadata fields ``meta[meta_ends[j - 1]:meta_ends[j]]``, heading,
    velocity), its ``foxglove.PoseInFrame`` in frame ``enu`` (position, orientation) and its
    ``foxglove.FrameTransform`` from ``enu`` to the child frame whose field's bytes are ``child_names``
    (the same translation and rotation). ``values[j]``: the ``SOL_*`` columns, doubles as bytes."""
    p = 0
    m0 = 0
    for j in range(t_ns.shape[0]):
        p = _location_fix(out, p, t_ns[j], fix_names, values, j, has_cov[j], SOL_COV_E, SOL_COV_N, SOL_COV_U,
                          meta, m0, meta_ends[j], True, SOL_HEADING, True, SOL_VEL)
        m0 = meta_ends[j]
        ends[j, 0] = p
        # PoseInFrame: timestamp, frame_id "enu", pose {position, orientation}
        p = _timestamp(out, p, t_ns[j])
        out[p], out[p + 1], out[p + 2], out[p + 3], out[p + 4] = 0x12, 3, 0x65, 0x6E, 0x75
        p += 5
        out[p] = 0x1A
        out[p + 1] = 4 + _doubles_body(values, j, SOL_POS, 3) + _doubles_body(values, j, SOL_QUAT, 4)
        p += 2
        p = _doubles(out, p, 0x0A, values, j, SOL_POS, 3)
        p = _doubles(out, p, 0x12, values, j, SOL_QUAT, 4)
        ends[j, 1] = p
        # FrameTransform: timestamp, parent "enu", child, translation, rotation
        p = _timestamp(out, p, t_ns[j])
        out[p], out[p + 1], out[p + 2], out[p + 3], out[p + 4] = 0x12, 3, 0x65, 0x6E, 0x75
        p += 5
        p = _copy(out, p, child_names)
        p = _doubles(out, p, 0x22, values, j, SOL_POS, 3)
        p = _doubles(out, p, 0x2A, values, j, SOL_QUAT, 4)
        ends[j, 2] = p
    return p


# -- a raw dump's times (dumps.raw.Retimer's rules, over columns) --------------------------------------------
BY_BAUD, BY_COUNTER, BY_UTC, BY_RATE = 0, 1, 2, 3  # how a dump is timed
# slots of the retimer's state: floats
F_LAST_T, F_CUR_T, F_SEG_T0, F_LAST_UTC, F_FIRST_HEADING = range(5)
# and integers
(S_HAVE_LAST, S_LAST_O, S_HAVE_CUR, S_CUR_O, S_COUNT, S_HAVE_SEQ, S_SEQ, S_HEADINGS, S_HAVE_UTC, S_FRAMES,
 S_TAGGED, S_CLAMPED, S_RESETS, S_BASE) = range(14)


@numba.njit(cache=True)
def _boundary(j, o, t, bt, fs, st, t_out, m_start, m_end, m_t, m_f0, m_carried, k, cur_f0,
              carried):  # pragma: no cover - compiled
    """Frame ``j`` at dump offset ``o``, time ``t``: the message before it is complete (written to slot
    ``k`` on). Returns (messages, first frame of the message being collected, whether that one began
    in an earlier call)."""
    if not st[S_HAVE_CUR]:
        if o > st[S_BASE]:  # bytes before the first frame: their own message, at the baud before it
            m_start[k], m_end[k], m_f0[k], m_carried[k] = st[S_BASE], o, j, False
            m_t[k] = t - (o - st[S_BASE]) * bt
            k += 1
    else:
        co = st[S_CUR_O]
        ct = fs[F_CUR_T]
        if o == co:
            t_out[j] = ct
            return k, cur_f0, carried
        earliest = ct + (o - co) * bt  # the previous message was still on the line
        if t < earliest - 1e-9:
            st[S_CLAMPED] += 1
            t = earliest
        m_start[k], m_end[k], m_t[k], m_f0[k], m_carried[k] = co, o, ct, cur_f0, carried
        k += 1
    st[S_BASE] = o
    st[S_HAVE_CUR] = 1
    st[S_CUR_O] = o
    fs[F_CUR_T] = t
    t_out[j] = t
    st[S_HAVE_LAST] = 1
    st[S_LAST_O] = o
    fs[F_LAST_T] = t
    return k, j, False


@numba.njit(cache=True)
def retime(o, has_seq, seq, has_utc, utc, has_tod, tod, rated, mode, bt, t_start, utc_origin, rate, modulus,
           fs, st, j0, finish, t_out, m_start, m_end, m_t, m_f0, m_carried):  # pragma: no cover - compiled
    """Times of frames at dump offsets ``o`` and the messages they complete, as ``Retimer._place``
    gives them (``mode`` BY_*; ``bt`` a byte's time at the baud); ``fs`` and ``st`` the state carried
    from the previous call, whose message being collected holds frames ``[0, j0)`` (their times in
    ``t_out`` already). Message k is ``[m_start, m_end)`` of the dump at ``m_t`` holding frames
    ``m_f0[k]`` up to the next message's (of this call; ``m_carried``: and those held from the earlier
    call). Returns (messages, frames still waiting for a first time tag, first frame of the message
    still being collected, whether that one began in an earlier call)."""
    n = o.shape[0]
    k = 0
    npend = 0
    cur_f0 = 0
    carried = st[S_HAVE_CUR] == 1
    for j in range(j0, n):
        oj = o[j]
        st[S_FRAMES] += 1
        tagged = False
        tag = 0.0
        if mode == BY_COUNTER and has_seq[j]:
            s = seq[j]
            backwards = True
            step = 0
            if st[S_HAVE_SEQ]:
                step = ((s - st[S_SEQ]) % modulus + modulus) % modulus
                backwards = step >= modulus // 2
            if backwards:
                if st[S_HAVE_SEQ]:  # the unit restarted: a new counter segment
                    st[S_RESETS] += 1
                if st[S_HAVE_LAST]:
                    fs[F_SEG_T0] = fs[F_LAST_T] + (oj - st[S_LAST_O]) * bt
                else:
                    fs[F_SEG_T0] = t_start + oj * bt
                st[S_COUNT] = 0
            else:
                st[S_COUNT] += step
            st[S_SEQ] = s
            st[S_HAVE_SEQ] = 1
            tag = fs[F_SEG_T0] + st[S_COUNT] / rate
            tagged = True
        elif mode == BY_UTC and (has_utc[j] or (has_tod[j] and st[S_HAVE_UTC])):
            if has_utc[j]:
                u = utc[j]
            else:  # time of day only (GGA): on the day of the last dated fix, nearest to it
                last = fs[F_LAST_UTC]
                day = np.floor(last / 86400.0) * 86400.0
                u = day + -1.0 * 86400.0 + tod[j]
                for kk in (0.0, 1.0):
                    cand = day + kk * 86400.0 + tod[j]
                    if abs(cand - last) < abs(u - last):
                        u = cand
            fs[F_LAST_UTC] = u
            st[S_HAVE_UTC] = 1
            tag = u - utc_origin
            tagged = True
        elif mode == BY_RATE and rate != 0.0 and rated[j]:
            if not st[S_HEADINGS]:
                fs[F_FIRST_HEADING] = t_start + oj * bt
            st[S_HEADINGS] += 1
            tag = fs[F_FIRST_HEADING] + (st[S_HEADINGS] - 1) / rate
            tagged = True
        if not tagged and not st[S_HAVE_LAST] and mode != BY_BAUD:
            npend += 1  # before the first time tag: placed back from it
            continue
        if tagged:
            st[S_TAGGED] += 1
            for p in range(j0, j0 + npend):  # the untagged frames before the first tag, back from it
                k, cur_f0, carried = _boundary(p, o[p], tag - (oj - o[p]) * bt, bt, fs, st, t_out, m_start,
                                               m_end, m_t, m_f0, m_carried, k, cur_f0, carried)
            npend = 0
            t = tag
        elif mode == BY_BAUD:
            t = t_start + oj * bt
        else:
            t = fs[F_LAST_T] + (oj - st[S_LAST_O]) * bt
        k, cur_f0, carried = _boundary(j, oj, t, bt, fs, st, t_out, m_start, m_end, m_t, m_f0, m_carried, k,
                                       cur_f0, carried)
    if npend and finish:  # no tag at all: by the baud from the start
        st[S_HAVE_LAST] = 1
        st[S_LAST_O] = 0
        fs[F_LAST_T] = t_start
        for p in range(j0, j0 + npend):
            t = fs[F_LAST_T] + (o[p] - st[S_LAST_O]) * bt
            k, cur_f0, carried = _boundary(p, o[p], t, bt, fs, st, t_out, m_start, m_end, m_t, m_f0,
                                           m_carried, k, cur_f0, carried)
        npend = 0
    return k, npend, cur_f0, carried


@numba.njit(cache=True)
def message_indexes(cids, logs, offsets, chans, counts, out):  # pragma: no cover - compiled
    """The message index records of a chunk's messages (channel, log time, offset in the chunk), one
    per channel in the order of each one's first message, into ``out``; ``chans`` and ``counts`` get
    the channels in that order and their messages. Returns (channels, bytes used)."""
    nch = 0
    where = np.empty(cids.shape[0], np.int64)
    for i in range(cids.shape[0]):
        c = cids[i]
        q = 0
        while q < nch and chans[q] != c:
            q += 1
        if q == nch:
            chans[q] = c
            counts[q] = 0
            nch += 1
        counts[q] += 1
        where[i] = q
    cursor = np.empty(nch, np.int64)
    p = 0
    for q in range(nch):
        out[p] = 0x07  # OP_MESSAGE_INDEX
        _le(out, p + 1, np.uint64(6 + 16 * counts[q]), 8)
        _le(out, p + 9, np.uint64(chans[q]), 2)
        _le(out, p + 11, np.uint64(16 * counts[q]), 4)
        cursor[q] = p + 15
        p += 15 + 16 * counts[q]
    for i in range(cids.shape[0]):
        q = where[i]
        _le(out, cursor[q], np.uint64(logs[i]), 8)
        _le(out, cursor[q] + 8, np.uint64(offsets[i]), 8)
        cursor[q] += 16
    return nch, p
