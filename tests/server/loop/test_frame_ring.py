"""The ring in shared memory that carries the loop process's frames to the API's."""

import numpy as np

from server.loop.loop_process import FrameRing
from server.loop.publisher import Frame

MODULES = ("A", "B", "C", "D")
N_CELLS = 12


def frame(k: int) -> Frame:
    """A frame whose every quantity says which one it is."""
    return Frame(
        t_ms=0.5 * k,
        step=k,
        v=np.full(N_CELLS, -60.0 + k),
        spikes=[k % N_CELLS],
        active=[i == k % 4 for i in range(4)],
        active_module=MODULES[k % 4],
        positions=np.full(4, 0.01 * k),
        efforts=np.full(4, -0.01 * k),
        direction="reverse" if k % 2 else "forward",
        state="running",
        x_cm=0.1 * k if k % 3 else None,
        markers_cm=np.full((3, 2), float(k)) if k % 3 else None,
        unix_s=1.7e9 + k,
    )


def test_a_frame_arrives_whole_and_a_lagging_reader_gets_the_newest_in_order():
    ring = FrameRing(N_CELLS, len(MODULES), slots=8)
    try:
        for k in range(3):
            ring.write(frame(k), MODULES)
        frames, count = ring.read_since(0, MODULES)
        assert count == 3 and [f.step for f in frames] == [0, 1, 2]
        got, want = frames[2], frame(2)
        assert got.v.tolist() == want.v.tolist() and got.spikes == want.spikes and got.active == want.active
        assert (got.active_module, got.direction, got.state) == ("C", "forward", "running")
        assert got.positions.tolist() == want.positions.tolist() and got.efforts.tolist() == want.efforts.tolist()
        assert got.x_cm == 0.2 and got.markers_cm.tolist() == [[2.0, 2.0]] * 3 and got.unix_s == want.unix_s
        assert frames[0].x_cm is None and frames[0].markers_cm is None  # no camera
        for k in range(3, 30):
            ring.write(frame(k), MODULES)
        frames, count = ring.read_since(3, MODULES)  # 27 behind a ring of 8
        assert count == 30 and [f.step for f in frames] == list(range(23, 30))
    finally:
        ring.close(unlink=True)


def test_a_row_rewritten_while_it_is_copied_is_left_out_not_read_half_new():
    ring = FrameRing(N_CELLS, len(MODULES), slots=8)

    class RewrittenWhileCopied(np.ndarray):
        """The ring's rows, where the writer begins on a row while a reader copies it: the reader has the
        row's first element, then the writer marks the row and rewrites the rest, then the reader copies that."""

        def copy(self, *args, **kwargs):
            first = float(self[0])
            self[0] = -1.0
            ring.layout.pack(self, frame(1000), MODULES)
            torn = np.ndarray.copy(self)
            torn[0] = first
            return torn

    try:
        for k in range(5):
            ring.write(frame(k), MODULES)
        rows = ring.rows
        ring.rows = rows.view(RewrittenWhileCopied)
        frames, count = ring.read_since(4, MODULES)
        assert count == 5 and frames == []  # its seq was step 4's, its voltages step 1000's
        ring.rows = rows
        ring.write(frame(5), MODULES)
        assert [f.step for f in ring.read_since(5, MODULES)[0]] == [5]
    finally:
        ring.close(unlink=True)
