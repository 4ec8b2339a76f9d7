"""What a study will cost before it runs: memory and time of the envelope
weights and the influence-zone solve, from the number of vertices V,
control points g and constraints, and the documented limits above which a
study is refused unless the caller allows it (``--allow-large``).

The model (2-core machine of 2026, numpy with OpenBLAS; coefficients fitted to
``make bench`` runs at g = 64 ... 1000 and V = 10^4 ... 10^6):

* memory: the dense weights W (V x g, float64), their squares in statistical
  mode, the working set of the interior-point method (up to about 60 g rows of
  g) and three g x g matrices;
* time: ``T_W V g`` (weights, constraint generation, utilization) plus
  ``T_NEWTON g^3`` (about a hundred dense Newton steps of the interior point
  method); spatial correlation adds cutting-plane rounds (``x CORRELATED``);
* the Monte Carlo: ``T_MC Q V g`` per pass over the Q samples (the float32 GEMM of
  every deviation and its fold), its memory bounded by its tiles.

The estimate is for planning, not a promise: it is usually within a factor of
two. Local B-spline bases are sparse and cost far less; they are estimated as
dense (an upper bound).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Estimate", "estimate_study", "estimate_envelopes", "check_bytes", "MAX_SECONDS", "MAX_BYTES",
           "MAX_CONTROL_POINTS", "variant_chunks", "AssemblyEstimate", "estimate_assembly", "MAX_JOINTS",
           "MAX_FIXTURE_DOFS"]

#: Refuse above these (seconds of the zone phase, bytes of peak memory, control points).
MAX_SECONDS = 600.0
MAX_BYTES = 8 * 1024**3
MAX_CONTROL_POINTS = 4096

T_W = 1.0e-7          # s per vertex and control point
T_NEWTON = 1.7e-8     # s per g^3
T_MC = 5.0e-11        # s per sample, vertex and control point of one Monte Carlo pass
CORRELATED = 3.0      # factor for the cutting-plane rounds of correlated statistical zones


@dataclass
class Estimate:
    """Estimated cost of the weights and zones of a study.

    Attributes
    ----------
    seconds : float
        Zone phase, including building W.
    bytes : int
        Peak memory of the weights and the solver.
    g, constraints : int
    """

    seconds: float
    bytes: int
    g: int
    constraints: int
    #: The Monte Carlo's passes over its samples (0: not estimated) and their time, s.
    samples: int = 0
    mc_seconds: float = 0.0

    def describe_monte_carlo(self) -> str:
        return f"a Monte Carlo of {self.samples:.3g} samples: about {_duration(self.mc_seconds)}"

    def describe(self) -> str:
        return (f"{self.g} control points and {self.constraints} constraints: about {_duration(self.seconds)} and "
                f"{_size(self.bytes)}")

    def over_limit(self) -> list[str]:
        """Which documented limits the estimate exceeds (empty: within them)."""
        out = [f"more than {MAX_CONTROL_POINTS} control points"] if self.g > MAX_CONTROL_POINTS else []
        return out + _over(self.seconds, self.bytes, self.mc_seconds)


def estimate_study(n_vertices: int, counts, mode: str = "worst_case", constraints: int | None = None,
                   correlated: bool = False, samples: int = 0, passes: int = 1) -> Estimate:
    """Estimate the weights + zones cost of a study.

    Parameters
    ----------
    n_vertices : int
        V, vertices of the part.
    counts : 3 ints
        Control points per axis.
    mode : {"worst_case", "statistical"}
    constraints : int, optional
        Sample points where the constraints are imposed (default: every vertex).
    correlated : bool
        Statistical zones with a spatial correlation.
    samples : int
        Q, samples of the Monte Carlo (0: not estimated).
    passes : int
        Passes of the Monte Carlo over Q samples (a calibration and its check, the free state of a
        restrained study add some).
    """
    g = 1
    for c in counts:
        g *= int(c)
    V = int(n_vertices)
    m = V if constraints is None else min(V, int(constraints))
    dense = 8 * V * g * (2 if mode == "statistical" else 1)
    working = 8 * min(m, 60 * g) * g
    newton = 3 * 8 * g * g
    seconds = T_W * (V + m) * g + T_NEWTON * g**3
    if correlated and mode == "statistical":
        seconds *= CORRELATED
    mc = T_MC * float(samples) * V * g * max(1, int(passes))
    return Estimate(float(seconds), int(dense + working + newton), g, m, int(samples), mc)


#: Refuse an assembly station above these (a body-in-white of about 5,000 spot welds is built in
#: stations of a few hundred each; each fixture DOF is a Green function over every node).
MAX_JOINTS = 20_000
MAX_FIXTURE_DOFS = 2_000
T_CCX_NODE = 5.0e-4      # s per node of an assembly's two CalculiX factorisations (SPOOLES, shells)
T_GREEN = 3.0e-6         # s per node and Green function (back substitution, results written and read)
T_JOINT = 2.0e-5         # s per joint (snapping, its checks, three equations in the decks)
CCX_BYTES_PER_NODE = 64 * 1024   # CalculiX's memory per node (shells expanded to solids, the factor)


@dataclass
class AssemblyEstimate:
    """Estimated cost of an assembly study before any of its work: each part's zones (one
    :class:`Estimate` each), CalculiX's two runs and their Green functions, the joints, the Monte
    Carlo. ``nodes`` counts every part's vertices."""

    parts: list
    nodes: int
    green_functions: int
    fixture_dofs: int
    joints: int
    seconds: float
    bytes: int
    mc_seconds: float

    def describe(self) -> str:
        return (f"{self.nodes} nodes, {self.fixture_dofs} fixture DOFs, {self.joints} joints and "
                f"{self.green_functions} Green functions: about {_duration(self.seconds)} and {_size(self.bytes)}, "
                f"and a Monte Carlo of about {_duration(self.mc_seconds)}")

    def over_limit(self) -> list[str]:
        """Which documented limits the estimate exceeds: a part's zones, the joints, the fixture DOFs,
        the time, the memory, the Monte Carlo (empty: within them)."""
        out = []
        for p, e in self.parts:
            out += [f"part '{p}': {why}" for why in e.over_limit() if "Monte Carlo" not in why]
        if self.joints > MAX_JOINTS:
            out.append(f"more than {MAX_JOINTS} joints")
        if self.fixture_dofs > MAX_FIXTURE_DOFS:
            out.append(f"more than {MAX_FIXTURE_DOFS} fixture DOFs")
        return out + _over(self.seconds, self.bytes, self.mc_seconds)


def estimate_assembly(parts, fixture_dofs: int, clamps: int, joints: int, samples: int,
                      mode: str = "worst_case") -> AssemblyEstimate:
    """Estimate an assembly study's cost.

    Parameters
    ----------
    parts : list of (name, n_vertices, counts)
        Each part's name, vertex count and control points per axis.
    fixture_dofs, clamps, joints : int
        Locator and clamp rows in all, the clamps among them, and the joints.
    samples : int
        Q of the Monte Carlo.
    """
    zones = [(name, estimate_study(V, counts, mode)) for name, V, counts in parts]
    n = int(sum(V for _, V, _ in parts))
    g = sum(e.g for _, e in zones)
    # Green functions: every DOF beyond a part's determinate six apart, up to three per clamp joined.
    greens = max(0, int(fixture_dofs) - 6 * len(parts)) + 3 * int(clamps)
    fields = 8 * 3 * n * (greens + 2 * int(fixture_dofs) + int(clamps))        # Green functions, S, T, G
    seconds = sum(e.seconds for _, e in zones) + T_CCX_NODE * n + T_GREEN * n * greens + T_JOINT * int(joints)
    nbytes = sum(e.bytes for _, e in zones) + CCX_BYTES_PER_NODE * n + 2 * fields + 2048 * int(joints)
    mc = T_MC * float(samples) * sum(V * (e.g + fixture_dofs / 3.0) for (_, V, _), (_, e) in zip(parts, zones)) * 2
    return AssemblyEstimate(zones, n, greens, int(fixture_dofs), int(joints), float(seconds), int(nbytes),
                            float(mc) if g else 0.0)


def estimate_envelopes(n_vertices: int, envelopes, mode: str = "worst_case") -> Estimate:
    """The cost of solving the zones of several envelopes in turn (a resolution sweep): their times
    added, the largest memory and control-point count. ``envelopes``: dicts with ``counts``."""
    parts = [estimate_study(n_vertices, e["counts"], mode) for e in envelopes]
    if not parts:
        return Estimate(0.0, 0, 0, 0)
    return Estimate(sum(e.seconds for e in parts), max(e.bytes for e in parts), max(e.g for e in parts),
                    max(e.constraints for e in parts))


def check_bytes(need: float, what: str, allow_large: bool = False) -> None:
    """Refuse (``ValueError``) a job whose arrays need more than :data:`MAX_BYTES`, saying how much
    and what, unless ``allow_large``."""
    if need > MAX_BYTES and not allow_large:
        raise ValueError(f"{what} needs about {need / 1024**3:.0f} GB, more than {MAX_BYTES / 1024**3:.0f} GB: "
                         "make it smaller, or allow large jobs (--allow-large)")


def _over(seconds: float, nbytes: float, mc_seconds: float) -> list[str]:
    """The time, memory and Monte Carlo limits an estimate exceeds, in words."""
    out = []
    if seconds > MAX_SECONDS:
        out.append(f"more than {_duration(MAX_SECONDS)}")
    if nbytes > MAX_BYTES:
        out.append(f"more than {MAX_BYTES / 1024**3:.0f} GB")
    if mc_seconds > MAX_SECONDS:
        out.append(f"a Monte Carlo of more than {_duration(MAX_SECONDS)}")
    return out


def _size(nbytes: float) -> str:
    return f"{nbytes / 1024**3:.1f} GB" if nbytes >= 0.1 * 1024**3 else f"{nbytes / 1024**2:.0f} MB"


def _duration(s: float) -> str:
    if s < 1:
        return "a second"
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


#: Bytes of a float64 working array of a few variants (never all K at once: at a million
#: vertices and K = 50, (V, 3K) float64 is 1.2 GB).
CHUNK_BYTES = 64 * 2**20


def variant_chunks(n_vertices: int, K: int, per_vertex: int = 1, limit: int | None = None) -> list[slice]:
    """Slices of the K variants whose (V, k * per_vertex) float64 array stays under ``limit`` bytes
    (default CHUNK_BYTES; at least one variant per slice)."""
    limit = CHUNK_BYTES if limit is None else limit
    step = max(1, int(limit) // max(1, 8 * int(n_vertices) * int(per_vertex)))
    return [slice(lo, min(K, lo + step)) for lo in range(0, K, step)]
