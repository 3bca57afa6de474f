"""The structure of a space robot (planar, or spatial with ``dimension = 3``): what the
derivation depends on.

A structure says how many arms there are, how many links each has, and which arms grip
the target. Everything else (masses, lengths, mass-centre fractions, mounts, grip points
and angles) is a number, a runtime input ``p`` of the generated code. A new structure
builds its own library; new numbers never rebuild.

The coordinates are ``q = [x0, y0, th0, then each arm's joint angles in order]``; with
the target welded, the chain has ``n + 3 - 3 g`` degrees of freedom (``g`` gripping
arms). The first gripping arm is the *primary* arm: the target pose follows from it
(paper eq. 10). Each other gripping arm adds three weld equations, solved for
*dependent* joint angles chosen by :meth:`Structure.dependent` (documented there).

A spatial structure (``dimension = 3``) has ``q = [p_0 (3), quaternion (4), joint
angles]`` (``nq``) and ``v = [base twist (6), joint rates]`` (``nv``); every gripping arm
after the first adds six weld equations, so ``n_f = nv + 6 - 6 g``. Its numbers (joint
origins and axes, masses, mass centres, inertia tensors, hands and grips) are runtime
inputs as well.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

__all__ = ["ArmStructure", "PAPER", "Structure"]


@dataclass(frozen=True)
class ArmStructure:
    """One arm: its number of revolute links and whether it grips the target."""

    n_links: int
    grips: bool


@dataclass(frozen=True)
class Structure:
    """The arms of a robot, in file order (see the module docstring)."""

    arms: tuple[ArmStructure, ...]
    dimension: int = 2

    @property
    def spatial(self) -> bool:
        """Whether the robot moves in 3D (``dimension = 3``)."""
        return self.dimension == 3

    @property
    def n(self) -> int:
        """Number of robot coordinates (``nq``)."""
        return (7 if self.spatial else 3) + sum(a.n_links for a in self.arms)

    @property
    def nq(self) -> int:
        """Length of q (with a quaternion for a spatial base)."""
        return self.n

    @property
    def nv(self) -> int:
        """Length of the rates v (a spatial base's twist has 6)."""
        return (6 if self.spatial else 3) + sum(a.n_links for a in self.arms)

    @property
    def gripping(self) -> tuple[int, ...]:
        """Indices of the gripping arms; the first is the primary arm."""
        return tuple(i for i, a in enumerate(self.arms) if a.grips)

    @property
    def primary(self) -> int:
        """Index of the primary arm (the first that grips)."""
        return self.gripping[0]

    @property
    def n_constraints(self) -> int:
        """Weld equations beyond the primary arm's: 3 (6 in 3D) per other gripping arm."""
        return (6 if self.spatial else 3) * (len(self.gripping) - 1)

    @property
    def n_f(self) -> int:
        """Degrees of freedom of the closed chain."""
        return self.nv - self.n_constraints

    def joints(self, arm: int) -> tuple[int, ...]:
        """Indices in q of the joint angles of arm ``arm``, proximal first.

        Parameters
        ----------
        arm : int
            Arm index.
        """
        start = (7 if self.spatial else 3) + sum(a.n_links for a in self.arms[:arm])
        return tuple(range(start, start + self.arms[arm].n_links))

    @property
    def dependent(self) -> tuple[int, ...]:
        """Indices in q of the dependent coordinates, in the order of their weld equations.

        The rule: for each gripping arm after the primary one (in file order), its last
        ``min(3, links)`` joint angles; an arm with fewer than three links takes the rest
        from the primary arm's joints, distal first. The base coordinates are never
        dependent (moving the base with all joint angles fixed moves the whole closed
        chain rigidly).
        """
        out: list[int] = []
        for a in self.gripping[1:]:
            out += self.joints(a)[-3:]
        # an arm of fewer than three links: the primary's joints, distal first, then the
        # other gripping arms' (a free arm's joints never enter a weld)
        spare = [i for a in self.gripping for i in reversed(self.joints(a)) if i not in out]
        for k, a in enumerate(self.gripping[1:]):
            short = 3 - min(3, self.arms[a].n_links)
            at = 3 * (k + 1) - short
            out[at:at] = spare[:short]
            spare = spare[short:]
        if len(out) != self.n_constraints:
            raise self.over_constrained_error()
        return tuple(out)

    def build_estimate(self) -> float:
        """Seconds a cold build (derive, emit, compile) takes on a 2-core machine, roughly:
        ``7 s (n / 9)^1.84 (L / 3)^0.5`` for n coordinates and arms of up to L links, fitted
        to measured builds (3g-3g 7.5 s, 4g-3g 9.0 s, 3g-3g-3g 12.8 s, 5g-5g 17.3 s, 4g-4g-4g
        18.3 s, 6g-6g 24.3 s, 8g-8g 49.3 s)."""
        if self.spatial:  # measured: s6g-6g 20 s (CasADi tree 1.3 s, emit 1.9 s, compile 18 s)
            return 20.0 * (self.nv / 18) ** 2
        longest = max(a.n_links for a in self.arms)
        return 7.0 * (self.n / 9) ** 1.84 * (longest / 3) ** 0.5

    @property
    def weld_joints(self) -> int:
        """Joint angles that enter the welds: those of the gripping arms."""
        return sum(self.arms[a].n_links for a in self.gripping)

    def over_constrained_error(self):
        """The error for a structure whose welds outnumber the joints that can satisfy them."""
        from .errors import CodegenError

        return CodegenError(
            f"structure {self.slug} is over-constrained: its {len(self.gripping)} gripping arms add "
            f"{self.n_constraints} weld equations beyond the first arm's, more than the {self.weld_joints} joint "
            "angles of the gripping arms (give the gripping arms more links, or fewer arms a grip)"
        )

    @property
    def independent(self) -> tuple[int, ...]:
        """Indices in q of the independent coordinates ``q_f``, in q order."""
        return self.independent_of(self.dependent)

    def independent_of(self, dependent) -> tuple[int, ...]:
        """The independent coordinates (q order) when ``dependent`` are the dependent ones.

        Parameters
        ----------
        dependent : sequence of int
            Indices in q.
        """
        dep = set(dependent)
        return tuple(i for i in range(self.n) if i not in dep)

    def partition(self, dependent=None):
        """The permutation (n - 3, n - 3) of the joints that a partition of eq. 12-17 is
        given by: rows selecting the independent joints (q order), then the dependent ones.

        Parameters
        ----------
        dependent : sequence of int, optional
            :attr:`n_constraints` joint indices in q (default :attr:`dependent`).

        Returns
        -------
        numpy.ndarray
        """
        import numpy as np

        dep = list(self.dependent if dependent is None else dependent)
        if len(dep) != self.n_constraints or len(set(dep)) != len(dep) or not all(3 <= i < self.n for i in dep):
            from .errors import CodegenError

            raise CodegenError(f"a partition of {self.slug} takes {self.n_constraints} distinct joints, got {dep}")
        joints = [i - 3 for i in self.independent_of(dep) if i >= 3] + [i - 3 for i in dep]
        return np.eye(self.n - 3)[joints]

    def dependent_of(self, partition) -> tuple[int, ...]:
        """Inverse of :meth:`partition`: the dependent coordinates (indices in q).

        Parameters
        ----------
        partition : (n - 3, n - 3) array
            A permutation of the joints.
        """
        import numpy as np

        rows = np.asarray(partition)[self.n - 3 - self.n_constraints :]
        return tuple(int(np.argmax(r)) + 3 for r in rows)

    @property
    def primary_has_dependent(self) -> bool:
        """Whether a joint of the primary arm is dependent (an arm of two links grips too)."""
        return bool(set(self.dependent) & set(self.joints(self.primary)))

    @property
    def n_dist(self) -> int:
        """Length of the plant disturbance vector d: base bias (3, spatial 6), viscous and
        Coulomb friction per joint, the Coulomb speed (1)."""
        if self.spatial:
            return 6 + 2 * (self.nv - 6) + 1
        return 3 + 2 * (self.n - 3) + 1

    def param_names(self) -> tuple[str, ...]:
        """Order of the parameter vector ``p`` of the generated code."""
        if self.spatial:
            return self._spatial_param_names()
        names = ["base.mass", "base.inertia", "target.mass", "target.inertia"]
        for k, arm in enumerate(self.arms):
            names += [f"arm{k}.mount.d", f"arm{k}.mount.psi"]
            if arm.grips:
                names += [f"arm{k}.grip.x", f"arm{k}.grip.y", f"arm{k}.grip.alpha"]
            for j in range(arm.n_links):
                names += [f"arm{k}.link{j}.{f}" for f in ("length", "mass", "inertia", "com")]
        return tuple(names)

    def _spatial_param_names(self) -> tuple[str, ...]:
        def vec(name: str, n: int) -> list[str]:
            return [f"{name}[{i}]" for i in range(n)]

        names = ["base.mass", *vec("base.inertia", 6), "target.mass", *vec("target.inertia", 6)]
        for k, arm in enumerate(self.arms):
            if arm.grips:
                names += vec(f"arm{k}.grip.xyz", 3) + vec(f"arm{k}.grip.rpy", 3)
            names += vec(f"arm{k}.hand.xyz", 3) + vec(f"arm{k}.hand.rpy", 3)
            for j in range(arm.n_links):
                pre = f"arm{k}.link{j}"
                names += vec(f"{pre}.origin.xyz", 3) + vec(f"{pre}.origin.rpy", 3) + vec(f"{pre}.axis", 3)
                names += [f"{pre}.mass", *vec(f"{pre}.com", 3), *vec(f"{pre}.inertia", 6)]
        return tuple(names)

    @property
    def slug(self) -> str:
        """A short name, e.g. ``3g-3g`` for two gripping three-link arms (``f``: free arm);
        a spatial structure starts with ``s`` (``s6g-6g``)."""
        return ("s" if self.spatial else "") + "-".join(f"{a.n_links}{'g' if a.grips else 'f'}" for a in self.arms)

    def as_json(self) -> dict:
        """The structure as JSON data (for the manifest and the build key)."""
        out: dict = {"arms": [{"n_links": a.n_links, "grips": a.grips} for a in self.arms]}
        if self.spatial:
            out["dimension"] = 3
        return out

    @classmethod
    def from_slug(cls, slug: str) -> Structure:
        """Inverse of :attr:`slug` (``"4g-3f"``: a gripping 4-link arm and a free 3-link one).

        Parameters
        ----------
        slug : str
            For example ``3g-3g``.

        Raises
        ------
        CodegenError
            Not of that form.
        """
        from .errors import CodegenError

        dimension = 3 if slug.startswith("s") else 2
        arms = []
        for part in slug.removeprefix("s").split("-"):
            if len(part) < 2 or not part[:-1].isdigit() or part[-1] not in "gf":
                raise CodegenError(
                    f"structure {slug!r}: each arm is <links>g (gripping) or <links>f (free), e.g. 3g-3g"
                )
            arms.append(ArmStructure(int(part[:-1]), part[-1] == "g"))
        if not any(a.grips for a in arms):
            raise CodegenError(f"structure {slug!r}: no arm grips the target")
        st = cls(tuple(arms), dimension)
        if st.n_constraints > st.weld_joints:
            raise st.over_constrained_error()
        return st

    @classmethod
    def from_json(cls, data: dict) -> Structure:
        """Inverse of :meth:`as_json`.

        Parameters
        ----------
        data : dict
            As written by :meth:`as_json`.
        """
        arms = tuple(ArmStructure(int(a["n_links"]), bool(a["grips"])) for a in data["arms"])
        return cls(arms, int(data.get("dimension", 2)))

    @property
    def digest(self) -> str:
        """SHA-256 of the structure (part of the build key)."""
        return hashlib.sha256(json.dumps(self.as_json(), sort_keys=True).encode()).hexdigest()


#: The paper's robot: two three-link arms, both gripping.
PAPER = Structure((ArmStructure(3, True), ArmStructure(3, True)))
