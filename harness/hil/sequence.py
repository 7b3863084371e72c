"""The peer's sequence numbers (docs/interfaces.md §7 index 2): a bounded window and re-synchronisation.

:class:`SequenceTracker` classifies each valid datagram's sequence number ``s`` against
the newest accepted one ``n``:

- ``0 < s − n ≤ window``: **newest** — it becomes the datagram the bridge applies;
- ``−window ≤ s − n ≤ 0``: **duplicate** (seen before) or **out-of-order** (not seen,
  older than the newest); counted, never applied;
- anything else: **out of window** — a forged or corrupted number, or a restarted peer;
  counted, never applied.

So no single number, however large, moves the window: the real peer's next datagram is
still within it. The link *synchronises* on ``resync_after`` consecutive arrivals that are
in order among themselves (each after the one before, by at most the window) and none of
which was accepted: at the start (so a forged *first* datagram is not applied either:
it is not followed by its own run) and whenever the peer restarts (its numbers start
again from 0, all out of window or behind the newest). Any accepted datagram breaks such a
run, so isolated duplicates, reorderings or forged numbers between the peer's datagrams
never re-synchronise the link. Of a synchronising run, the last becomes the newest (the
others it supersedes are not applied, as in any burst).

Counts: ``unique`` distinct sequence numbers received, ``lost`` the numbers between the
first and the newest of each synchronised stretch never received (summed over
stretches), ``out_of_window`` the datagrams outside the window plus those received
before the first synchronisation that were not part of the run that achieved it.
"""

from __future__ import annotations

__all__ = ["SequenceTracker", "NEWEST", "DUPLICATE", "OUT_OF_ORDER", "OUT_OF_WINDOW", "PENDING"]

SEQ_WINDOW = 10_000
RESYNC_AFTER = 10
NEWEST, DUPLICATE, OUT_OF_ORDER, OUT_OF_WINDOW, PENDING = range(5)


class SequenceTracker:
    """Classifies sequence numbers; :meth:`take` returns one of the codes above."""

    def __init__(self, window: int = SEQ_WINDOW, resync_after: int = RESYNC_AFTER) -> None:
        if window < 1:
            raise ValueError(f"sequence window {window} must be >= 1")
        if resync_after < 2:  # 1 would follow any single number: no window at all
            raise ValueError(f"resync_after {resync_after} must be >= 2")
        self.window = int(window)
        self.resync_after = int(resync_after)
        self._slots = 1 << max(12, (2 * self.window).bit_length())  # > window: exact duplicates
        self._seen = [-1] * self._slots
        self._run: list[int] = []  # consecutive unaccepted arrivals in order among themselves
        self._run_counted = 0  # of those, how many the current stretch counted as unique (out-of-order)
        self.synced = False
        self.newest = -1
        self.first: int | None = None  # first sequence number of the current stretch
        self.first_ever: int | None = None
        self._unique = 0  # current stretch
        self._unique_before = 0
        self._lost_before = 0
        self._pending = 0  # arrivals before the first synchronisation
        self.duplicate = self.out_of_order = 0
        self._out_of_window = 0
        self.resyncs = 0

    def take(self, s: int) -> int:
        """Classify sequence number ``s`` (an integer 0 … 2^53 − 1, checked by the codec)."""
        if not self.synced:
            self._pending += 1
            return NEWEST if self._extend(s) else PENDING
        d = s - self.newest
        if 0 < d <= self.window:
            self._run.clear()
            self._accept(s)
            return NEWEST
        if -self.window <= d <= 0:
            slot = s & (self._slots - 1)
            if self._seen[slot] == s:
                self.duplicate += 1
                code = DUPLICATE
            else:
                self._seen[slot] = s
                self._unique += 1
                self.out_of_order += 1
                code = OUT_OF_ORDER
        else:
            self._out_of_window += 1
            code = OUT_OF_WINDOW
        return NEWEST if self._extend(s, code == OUT_OF_ORDER) else code

    def _accept(self, s: int) -> None:
        self.newest = s
        self._seen[s & (self._slots - 1)] = s
        self._unique += 1

    def _extend(self, s: int, counted: bool = False) -> bool:
        """Add ``s`` to the run of unaccepted arrivals; synchronise on it when the run is long enough."""
        run = self._run
        if run and 0 < s - run[-1] <= self.window:
            run.append(s)
            self._run_counted += counted
        else:
            run[:] = [s]
            self._run_counted = int(counted)
        if len(run) < self.resync_after:
            return False
        self._synchronise()
        return True

    def _synchronise(self) -> None:
        run = self._run
        if self.synced:  # the old stretch ends; the run's members count in the new one only
            self.resyncs += 1
            self._unique -= self._run_counted
            self._lost_before += self._stretch_lost()
            self._unique_before += self._unique
        else:
            self._out_of_window += self._pending - len(run)
            self.first_ever = run[0]
            self.synced = True
        self._seen = [-1] * self._slots
        self.first, self.newest, self._unique = run[0], run[-1], len(run)
        mask = self._slots - 1
        for s in run:
            self._seen[s & mask] = s
        run.clear()
        self._run_counted = 0

    def _stretch_lost(self) -> int:
        if self.first is None:
            return 0
        return max(0, self.newest - self.first + 1 - self._unique)

    @property
    def lost(self) -> int:
        return self._lost_before + self._stretch_lost()

    @property
    def unique(self) -> int:
        return self._unique_before + self._unique

    @property
    def out_of_window(self) -> int:
        """Out of window, plus (before the first synchronisation) every arrival so far."""
        return self._out_of_window + (0 if self.synced else self._pending)
