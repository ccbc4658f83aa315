"""Several landing pads in one config (``[board]`` plus ``[[landing.pads]]``): the pads and the
one chosen at start-up. Below config/ so that the config can hold them; which pad is chosen
while flying is :class:`landing_target.vision.pads.PadSelector`'s."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from landing_target.model.board import BoardSpec


@dataclass(frozen=True)
class NamedPad:
    """One pad: its name (what ``[landing] pad`` and the pad file say) and its board.

    The board's frame is the pad's own (origin at its landing point), as for ``[board]``."""

    name: str
    board: BoardSpec


@dataclass(frozen=True)
class PadSet:
    """Every pad of a config, and the one chosen at start-up (``initial``)."""

    pads: tuple[NamedPad, ...]
    initial: str

    def __post_init__(self) -> None:
        names = [p.name for p in self.pads]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"pad names must be distinct and at least one: {names}")
        if self.initial not in names:
            raise ValueError(f"pad {self.initial!r} is not one of {names}")

    @classmethod
    def single(cls, board: BoardSpec, name: str = "board") -> PadSet:
        return cls((NamedPad(name, board),), name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.pads)

    def pad(self, name: str) -> NamedPad | None:
        for p in self.pads:
            if p.name == name:
                return p
        return None

    @cached_property
    def all_ids(self) -> frozenset[int]:
        return frozenset().union(*(p.board.ids for p in self.pads))

    @cached_property
    def detection_board(self) -> BoardSpec:
        """The board the detector is built for: with one pad that pad itself (nothing changes);
        with several, every pad's markers as one list (the detector needs only the ids, sizes
        and their arrangement for its tracking window, never a pose)."""
        if len(self.pads) == 1:
            return self.pads[0].board
        first = self.pads[0].board
        markers = tuple(m for p in self.pads for m in p.board.markers)
        return BoardSpec(first.dictionary, first.dictionary_file, markers, "markers")
