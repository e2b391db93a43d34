"""Signatures (sequences of triplets) and orbit types (cyclic mode sequences)."""

from __future__ import annotations

from ..errors import SignatureError
from .model import HybridSystem


def cyclic_modes(modes: list) -> tuple:
    """Modes in order with equal neighbours merged, also across the wrap.

    The start is left where it is; :func:`classify` compares up to rotation.
    """
    seq = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    if len(seq) > 1 and seq[0] == seq[-1]:
        seq.pop()
    return tuple(seq)


def _rotations(seq: tuple):
    return [seq[i:] + seq[:i] for i in range(len(seq))] or [seq]


def classify(system: HybridSystem, cyclic: tuple) -> str:
    """Name of the orbit type whose cyclic mode sequence is ``cyclic`` up to rotation.

    Unknown sequences get a descriptive name such as
    ``"other: stick-forward-stick-forward"`` rather than an error.
    """
    rots = _rotations(tuple(cyclic))
    for name, pattern in system.orbit_types.items():
        if tuple(pattern) in rots:
            return name
    # describe, starting from the first mode of the first declared pattern if present
    first = next(iter(system.modes))
    start = next((r for r in rots if r and r[0] == first), rots[0])
    return "other: " + "-".join(start)


def check_signature(system: HybridSystem, signature: list, cyclic: bool = True) -> list:
    """Validate that each triplet can be followed by the next one.

    A triplet ending at a physical event must be followed by a mode that the
    event's transition rules can select; a wrap triplet keeps its mode.
    Returns the list of Triplet objects. Raises :class:`SignatureError`
    naming the broken link.
    """
    if not signature:
        wraps = [t.name for t in system.triplets.values()
                 if system.wrap and (t.event, t.reset) == system.wrap]
        raise SignatureError("the signature is empty; give at least one triplet (an orbit "
                             "without events is one segment ended by the wrap: "
                             f"{' or '.join(wraps) or 'declare a wrap triplet'}; "
                             "Orbit.bvp_signature chooses it)")
    trips = []
    for k, name in enumerate(signature):
        if name not in system.triplets:
            raise SignatureError(f"segment {k + 1}: unknown triplet {name!r}; "
                                 f"known: {', '.join(system.triplets)}")
        trips.append(system.triplets[name])
    links = list(zip(trips, trips[1:]))
    if cyclic:
        links.append((trips[-1], trips[0]))
    for k, (a, b) in enumerate(links):
        if system.wrap and (a.event, a.reset) == system.wrap:
            if b.mode != a.mode:
                raise SignatureError(
                    f"segment {k + 1} ({a.name}) wraps the period in mode {a.mode!r}, "
                    f"so the next segment must also be in {a.mode!r}, not {b.name} ({b.mode})")
            continue
        tr = system.transitions.get((a.mode, a.event))
        if tr is None:
            raise SignatureError(f"segment {k + 1} ({a.name}): event {a.event!r} does not "
                                 f"end mode {a.mode!r}")
        targets = [r.mode for r in tr.rules]
        if b.mode not in targets:
            raise SignatureError(
                f"broken link after segment {k + 1}: {a.name} ends with {a.event} in mode "
                f"{a.mode!r}, which leads to {' or '.join(map(repr, targets))}, but the next "
                f"segment {b.name} is in mode {b.mode!r}")
        if tr.reset != a.reset:
            raise SignatureError(f"segment {k + 1} ({a.name}) uses reset {a.reset!r}, but the "
                                 f"transition on {a.event} resets with {tr.reset!r}")
    return trips
