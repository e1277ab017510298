"""The scenario schema: pydantic models of a scenario's tables, and the rules across keys.

A scenario is a TOML document validated by the models below; unknown keys are errors. Values are
strict (``"3"`` is not a number); values that are not physical (non-positive masses, lengths,
durations; NaN or inf where not meaningful) and settings that contradict each other
(``Scenario._consistent``) are errors too. `validate_scenario` raises every failure as one
`ScenarioError` naming the dotted key path and the rule broken (`messages`, docs/errors.md).
Files, built-in names and ``--set`` overrides are read by `sources`.
"""

from __future__ import annotations

import itertools
import math
from typing import Annotated, Any, Literal

import pydantic
import tomli_w
from pydantic import BaseModel, ConfigDict, Field

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA, GEO_MEAN_MOTION, MU_EARTH
from coulomb_formation.errors import closest, did_you_mean
from coulomb_formation.scenario.keys import KeyPathError, dotted_keys, get_key, split_key
from coulomb_formation.scenario.messages import ScenarioError, format_errors


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)


PositiveFinite = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class Orbit(_Section):
    """Circular reference orbit: mean_motion, or radius_m (then W = sqrt(MU_EARTH / r^3))."""

    mean_motion: PositiveFinite = Field(
        GEO_MEAN_MOTION, description="mean motion W of the reference orbit, rad/s"
    )
    radius_m: PositiveFinite | None = Field(
        None, description="orbit radius, m; alternative to mean_motion (mu = 3.986004418e14)"
    )

    @pydantic.model_validator(mode="after")
    def _mean_motion_from_radius(self) -> Orbit:
        if self.radius_m is None:
            return self
        w = math.sqrt(MU_EARTH / self.radius_m**3)
        if "mean_motion" in self.model_fields_set and not math.isclose(
            self.mean_motion, w, rel_tol=1e-9
        ):
            raise ValueError(
                f"give mean_motion or radius_m, not both (radius_m = {self.radius_m:g} m means "
                f"mean_motion = {w:.10g} rad/s, not {self.mean_motion:.10g})"
            )
        object.__setattr__(self, "mean_motion", w)  # no re-validation loop
        return self


class Physics(_Section):
    """Coulomb constant and Debye length. Without ``debye_length_m`` the Debye length follows
    from ``[plasma]`` (`Plasma.debye`; docs/physics.md#plasma), else it is inf (vacuum)."""

    coulomb_constant: PositiveFinite = Field(COULOMB_CONSTANT_CODATA, description="N m^2/C^2")
    debye_length_m: Annotated[float, Field(gt=0, allow_inf_nan=True)] = Field(
        math.inf, description="Debye length, m; inf = vacuum; default: from [plasma], else inf"
    )

    @pydantic.field_validator("debye_length_m")
    @classmethod
    def _not_nan(cls, v: float) -> float:
        if math.isnan(v):
            raise ValueError("must be a positive number or inf (vacuum), not nan")
        return v


Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class Sphere(_Section):
    """One conducting sphere of a craft (docs/actuation.md, docs/physics.md#electrostatics):
    its centre's offset from the craft's centre of mass in the body frame, which is aligned with
    the Hill frame (attitude is not modelled), and its radius."""

    offset_m: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="m, Hill axes")
    radius_m: PositiveFinite = Field(description="m")


Spheres = Annotated[list[Sphere], Field(min_length=1)]


class Formation(_Section):
    """The craft: the model that moves them, their mass, spheres and potential limit."""

    model: Literal["collinear", "cartesian"] = Field(
        "collinear",
        description="collinear: the paper's reduced model; cartesian: N free craft (truth model)",
    )
    mass_kg: PositiveFinite = Field(100.0, description="mass of each craft, kg")
    radius_m: PositiveFinite = Field(1.0, description="radius of each craft's sphere, m")
    spheres: Spheres | None = Field(
        None,
        description="cartesian model: every craft's spheres (default: one sphere of radius_m "
        "at the centre); [[craft]] spheres overrides it per craft",
    )
    max_potential_V: Annotated[float, Field(gt=0)] = Field(
        math.inf,
        description="largest |craft potential|, V; inf = no limit (the law's charge limit; with "
        "actuation.kind = 'potential' the commanded potentials are clipped to it)",
    )
    gravity: Literal["exact", "linear"] = Field(
        "exact",
        description="cartesian model: exact two-body or linear (Clohessy-Wiltshire) gravity",
    )


class Craft(_Section):
    """One craft of the cartesian model: Hill-frame state relative to the rotating frame."""

    position_m: Vec3
    velocity_mps: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    mass_kg: PositiveFinite | None = Field(None, description="kg; default formation.mass_kg")
    radius_m: PositiveFinite | None = Field(None, description="m; default formation.radius_m")
    spheres: Spheres | None = Field(
        None, description="this craft's spheres; default formation.spheres, else one of radius_m"
    )


NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=True)]
NonNegativeFinite = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class Actuation(_Section):
    """How the law's charges are realised (docs/actuation.md, docs/physics.md#actuation).

    ``charge`` (default): the craft carry the law's charges (ideal). ``potential``: they become
    potential commands C^-1 Q_law (C the formation's capacitance matrix, clipped to
    formation.max_potential_V), held by an emitter of |current| <= ``max_current_A`` against the
    ``[plasma]`` currents (0: no emitter, the craft floats), in the quasi-static limit of a local
    loop of time constant ``loop_time_constant_s``. Cartesian model only.
    """

    kind: Literal["charge", "potential"] = Field(
        "charge",
        description="charge: the craft carry the law's charges; potential: emitters hold "
        "potential commands (cartesian model)",
    )
    max_current_A: NonNegative | Annotated[list[NonNegative], Field(min_length=1)] = Field(
        math.inf, description="emitter current limit, A, one for all or one per craft; inf: none"
    )
    loop_time_constant_s: PositiveFinite = Field(
        1e-3, description="time constant of the emitter's local potential loop, s"
    )

    @pydantic.field_validator("max_current_A")
    @classmethod
    def _not_nan(cls, v: float | list[float]) -> float | list[float]:
        if any(math.isnan(x) for x in (v if isinstance(v, list) else [v])):
            raise ValueError("must be a number >= 0 or inf, not nan")
        return v

    def max_current(self, n_craft: int) -> list[float]:
        """The emitter limit of each of ``n_craft`` craft, A."""
        v = self.max_current_A
        return [float(x) for x in v] if isinstance(v, list) else [float(v)] * n_craft


class Plasma(_Section):
    """The plasma around the formation (docs/physics.md#plasma): a Maxwellian electron-ion
    plasma (temperatures in eV), photoemission of sunlit surfaces, and when the craft are lit.

    ``sunlight``: "always", "never" or "equinox" (cylindrical Earth shadow, the Sun in the orbit
    plane at ``sun_angle_rad`` from the Hill +x axis toward +y at t = 0). ``debye``: the Debye
    length that ``physics.debye_length_m`` defaults to, "electron" sqrt(eps0 kT_e / (n_e e^2)) or
    "combined" with the ions.
    """

    electron_density_m3: NonNegativeFinite = Field(description="electron density, m^-3")
    electron_temperature_eV: PositiveFinite = Field(description="electron temperature, eV")
    ion_density_m3: NonNegativeFinite | None = Field(
        None, description="m^-3; default electron_density_m3"
    )
    ion_temperature_eV: PositiveFinite | None = Field(
        None, description="eV; default electron_temperature_eV"
    )
    ion_mass_amu: PositiveFinite = Field(1.0, description="ion mass, u (a proton: 1.00728)")
    photo_current_A_m2: NonNegativeFinite = Field(
        2e-5, description="photoelectron current density of a sunlit surface, A/m^2"
    )
    photo_temperature_eV: PositiveFinite = Field(2.0, description="photoelectron temperature, eV")
    sunlight: Literal["always", "never", "equinox"] = Field(
        "always", description="when the craft are lit: always, never, equinox (Earth shadow)"
    )
    sun_angle_rad: Finite = Field(
        0.0, description="Sun direction at t = 0 in the orbit plane, from Hill +x toward +y, rad"
    )
    debye: Literal["electron", "combined"] = Field(
        "electron", description="Debye length of the electrons, or combined with the ions"
    )

    def model(self):
        """The `physics.plasma.Plasma` pytree of these values."""
        from coulomb_formation.physics.plasma import make_plasma

        return make_plasma(
            self.electron_density_m3,
            self.electron_temperature_eV,
            self.ion_density_m3,
            self.ion_temperature_eV,
            self.ion_mass_amu,
            self.photo_current_A_m2,
            self.photo_temperature_eV,
        )

    def debye_length_m(self) -> float:
        """The Debye length of this plasma, m (`physics.plasma.debye_length`, kind ``debye``)."""
        from coulomb_formation.physics.plasma import debye_length

        return float(debye_length(self.model(), self.debye))


_THETA = "out-of-plane angle of the line (from the orbit plane), rad"
_PSI = "in-plane angle of the line from the radial direction, rad"
_L12 = "distance of craft 1 and 2, m"
_L23 = "distance of craft 2 and 3, m"


class ReducedState(_Section):
    """The initial state: theta, psi (rad), l12, l23 (m) and their rates."""

    theta: Finite = Field(0.0, description=_THETA)
    psi: Finite = Field(0.0, description=_PSI)
    l12: PositiveFinite = Field(40.0, description=_L12)
    l23: PositiveFinite = Field(30.0, description=_L23)
    theta_dot: Finite = Field(0.0, description="rate of theta, rad/s")
    psi_dot: Finite = Field(0.0, description="rate of psi, rad/s")
    l12_dot: Finite = Field(0.0, description="rate of l12, m/s")
    l23_dot: Finite = Field(0.0, description="rate of l23, m/s")

    def as_list(self) -> list[float]:
        return [getattr(self, k) for k in type(self).model_fields]


class Target(_Section):
    """The static target configuration X_d."""

    theta: Finite = Field(0.0, description=_THETA)
    psi: Finite = Field(0.0, description=_PSI)
    l12: PositiveFinite = Field(40.0, description=_L12)
    l23: PositiveFinite = Field(30.0, description=_L23)

    def as_list(self) -> list[float]:
        return [self.theta, self.psi, self.l12, self.l23]


class Controller(BaseModel):
    """``name`` of a registered controller; the other keys are that controller's settings."""

    model_config = ConfigDict(extra="allow")
    name: str = Field(
        "paper-smc",
        description="a registered controller (paper-smc, smc-realizable, formation-keeping, ...)",
    )
    sample_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="zero-order-hold sampling period of the controller, s; 0 = continuous"
    )

    def settings(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class PaperDisturbanceSpec(_Section):
    """The paper's disturbance on the length equations: a1 sin(w1 t) on l12, a2 sin(w2 t) on
    l23 (paper Section 3; models/disturbance.py)."""

    kind: Literal["paper"] = Field("paper", description="paper (the disturbance) or none")
    a1: Finite = Field(1.76e-6, description="amplitude on l12, m/s^2")
    w1: Finite = Field(1.3905e-5, description="angular frequency on l12, rad/s")
    a2: Finite = Field(2.33e-6, description="amplitude on l23, m/s^2")
    w2: Finite = Field(3.4327e-5, description="angular frequency on l23, rad/s")


class NoDisturbanceSpec(_Section):
    """No disturbance."""

    kind: Literal["none"] = Field("none", description="paper (the disturbance) or none")


DisturbanceSpec = Annotated[PaperDisturbanceSpec | NoDisturbanceSpec, Field(discriminator="kind")]


class Solver(_Section):
    """Integrator settings (diffrax). Defaults chosen by benchmarks/solvers.py."""

    method: Literal["tsit5", "dopri5", "dopri8", "kvaerno5"] = Field(
        "tsit5", description="diffrax method: tsit5, dopri5, dopri8 or kvaerno5"
    )
    rtol: PositiveFinite = Field(1e-9, description="relative tolerance of the step control")
    atol: PositiveFinite = Field(1e-12, description="absolute tolerance (SI units of the state)")
    max_steps: Annotated[int, Field(gt=0)] = Field(
        200_000, description="most steps of one run (more: a solver fault)"
    )
    min_step_s: PositiveFinite = Field(
        1e-6, description="a step size below this ends the run as a fault (dt_min), s"
    )


class Limits(_Section):
    """Bounds that end a run as a fault (docs/errors.md), checked at every step by an event.

    Collision: a centre distance r_ij falls to the contact distance
    d_ij = max(min_distance_m, e_i + e_j), e_c = max_k (|d_k| + R_k) the extent of craft c's
    spheres (its radius R_c for one sphere at the centre; `contact_distances_m`). Escape: a
    centre distance exceeds ``max_length_m``. Singularity: the reduced model's |theta| reaches
    ``max_abs_theta_deg`` (its equations hold tan(theta), paper Eq. 13-14, singular at 90 deg).
    """

    max_length_m: PositiveFinite = Field(1.0e4, description="escape bound on centre distances, m")
    min_distance_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        0.0, description="keep-out distance between craft centres, m (at least e_i + e_j)"
    )
    max_abs_theta_deg: Annotated[float, Field(gt=0, lt=90)] = Field(
        89.0, description="|theta| bound of the reduced model, deg"
    )


#: Output samples a run may ask for (duration / output_dt); beyond it the arrays would not fit.
MAX_OUTPUT_SAMPLES = 10_000_000


_DIST = "uniform on [low, high) or normal (mean, std)"


class UniformDispersion(_Section):
    """Uniform on [low, high)."""

    dist: Literal["uniform"] = Field(description=_DIST)
    low: Finite = Field(description="lower bound, in the unit of the dispersed key")
    high: Finite = Field(description="upper bound, in the unit of the dispersed key")

    @pydantic.model_validator(mode="after")
    def _ordered(self) -> UniformDispersion:
        if not self.high > self.low:
            raise ValueError("high must be greater than low")
        return self


class NormalDispersion(_Section):
    """Normal (Gaussian) with mean and standard deviation std >= 0."""

    dist: Literal["normal"] = Field(description=_DIST)
    mean: Finite = Field(description="mean, in the unit of the dispersed key")
    std: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(
        description="standard deviation, in the unit of the dispersed key"
    )


Dispersion = Annotated[UniformDispersion | NormalDispersion, Field(discriminator="dist")]

#: Keys that select code rather than numbers: dispersing them would change the compiled program.
_STRUCTURAL_KEYS = (
    "name",
    "description",
    "duration_h",
    "output_dt_s",
    "solver",
    "campaign",
    "dispersions",
    "formation.model",
    "controller.name",
    "disturbance.kind",
)


def _is_number(value: Any) -> bool:
    """A value a dispersion can replace: an int or float, not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _closest_number_key(mapping: dict[str, Any], key: str, exc: KeyPathError) -> str:
    """`` did you mean 'initial.l12'?`` for a dispersed key not in the scenario: the closest
    numeric key of the table it names (``initial.l99``), or of the whole scenario where that
    table does not exist (``intial.theta``); structural keys are never suggested."""
    numeric = [
        k
        for k in dotted_keys(mapping)
        if not any(k == s or k.startswith(s + ".") for s in _STRUCTURAL_KEYS)
        and _is_number(get_key(mapping, k))
    ]
    parts = split_key(key)
    if exc.prefix == key and len(parts) > 1:  # the table exists, its last part does not
        table = key[: len(key) - len(parts[-1])]
        name = closest(parts[-1], [k[len(table) :] for k in numeric if k.startswith(table)])
        return f"; did you mean {table + name!r}?" if name else ""
    return did_you_mean(key, numeric)


class Campaign(_Section):
    """Monte Carlo settings (`coulomb_formation.campaign`). Defaults chosen by
    benchmarks/montecarlo.py.

    ``integrator = "auto"`` (default): chosen per scenario (`campaign.plan.choose_integrator`):
    ``"adaptive"`` for a sampled controller, ``"safe"`` for the truth model, ``"exponential"``
    for the reduced model under a law returning charge products (the paper's: its closed-loop
    Jacobian stays that at the target), ``"fixed"`` otherwise (reduced-model laws whose Jacobian
    moves: charge limits, moving references). ``"fixed"``: explicit Runge-Kutta ``method`` on a
    fixed time grid shared by all runs of a batch (no lockstep waste under vmap): steps of
    ``start_dt_s`` (None: 1 s) for the first ``start_s`` (None: 1200 s; the initial transient of
    the boundary layer), then ``dt_s`` (None: 90 % of the method's explicit stability limit for
    the closed loop).
    ``"exponential"``: ETDRK4 (integrators/etdrk4.py) on the same kind of grid, the closed-loop
    Jacobian at the target integrated exactly, ``start_dt_s`` None: 0.5 s, ``start_s`` None: 300 s,
    ``dt_s`` None: 300 s
    (at most ``output_dt_s``).
    ``"adaptive"``: the scenario's ``[solver]`` (diffrax PID step control), vmapped.
    ``"safe"``: adaptive Dopri8 at rtol 1e-9 per 1e-6 of the guarantee below (1e-8 for the
    default 1e-5 rad; `campaign.plan.safe_solver`), vmapped.
    Accuracy: a run stored ``ok`` by ``fixed`` or ``exponential`` has a global error estimate at
    every sample within ``error_angle_rad`` (angles) and ``error_length_m`` (lengths, positions);
    a run whose estimate is larger is re-solved by the safe integrator and labelled so in the
    store (docs/monte-carlo.md#accuracy).
    Success (campaign-report): over the last 6 h of the run (`reporting.metrics.WINDOW_H`, the
    steady-state window of ``coulomb reproduce``) |l12 - l12_d|, |l23 - l23_d| <= length_tol_m
    and |theta - theta_d|, |psi - psi_d| <= angle_tol_rad.
    """

    integrator: Literal["auto", "fixed", "exponential", "adaptive", "safe"] = Field(
        "auto", description="auto, fixed, exponential, adaptive or safe (docs/monte-carlo.md)"
    )
    method: Literal["bosh3", "tsit5", "dopri5", "ralston", "heun"] = Field(
        "bosh3", description="explicit Runge-Kutta method of the fixed grid"
    )
    dt_s: PositiveFinite | None = Field(None, description="step of the fixed grid after start_s, s")
    start_s: Annotated[float | None, Field(ge=0, allow_inf_nan=False)] = Field(
        None,
        description="length of the initial transient on the finer start_dt_s grid, s "
        "(None: 300 s for exponential, 1200 s for fixed)",
    )
    start_dt_s: PositiveFinite | None = Field(None, description="step during start_s, s")
    batch_size: Annotated[int, Field(gt=0)] | None = Field(
        None,
        description="runs per compiled batch; none: chosen from the number of runs "
        "(`campaign.plan.batch_size_for`: 500, 250 or 100, at least 4 batches when it can)",
    )
    length_tol_m: PositiveFinite = Field(
        0.01, description="tolerance on |l12 - l12_d|, |l23 - l23_d|, m"
    )
    angle_tol_rad: PositiveFinite = Field(
        0.01, description="tolerance on |theta - theta_d|, |psi - psi_d|, rad"
    )
    error_angle_rad: PositiveFinite = Field(
        1e-5, description="accuracy of every run stored ok: angles, rad"
    )
    error_length_m: PositiveFinite = Field(
        1e-3, description="accuracy of every run stored ok: lengths and positions, m"
    )


class Scenario(_Section):
    name: str = Field(description="scenario name (default: the file's name)")
    description: str = Field("", description="one line, shown by coulomb list")
    duration_h: PositiveFinite = Field(description="simulated time, h")
    output_dt_s: PositiveFinite = Field(60.0, description="output sampling interval, s")
    orbit: Orbit = Orbit()
    physics: Physics = Physics()
    formation: Formation = Formation()
    actuation: Actuation = Actuation()
    plasma: Plasma | None = Field(None, description="the plasma; none: vacuum, no currents")
    initial: ReducedState = ReducedState()
    target: Target = Target()
    controller: Controller = Controller()
    disturbance: DisturbanceSpec = NoDisturbanceSpec()
    solver: Solver = Solver()
    campaign: Campaign = Campaign()
    dispersions: dict[str, Dispersion] = Field(
        default_factory=dict, description="Monte Carlo dispersions by dotted key (campaign/)"
    )
    craft: list[Craft] = Field(
        default_factory=list,
        description="cartesian model: [[craft]] tables; none = three craft placed from [initial]",
    )

    limits: Limits = Limits()

    @property
    def n_craft(self) -> int:
        return len(self.craft) or 3

    @property
    def debye_from_plasma(self) -> bool:
        """True where the Debye length is the plasma's (``[plasma]`` given, and no
        ``physics.debye_length_m``)."""
        return self.plasma is not None and "debye_length_m" not in self.physics.model_fields_set

    @pydantic.model_validator(mode="after")
    def _debye_length(self) -> Scenario:
        """physics.debye_length_m, not given, follows from [plasma] (docs/physics.md#plasma)."""
        if self.debye_from_plasma:
            assert self.plasma is not None
            object.__setattr__(self.physics, "debye_length_m", self.plasma.debye_length_m())
        return self

    @pydantic.model_validator(mode="after")
    def _actuation(self) -> Scenario:
        """Sphere layouts, [actuation] and [plasma] against the model (docs/actuation.md)."""
        problems = []
        cartesian = self.formation.model == "cartesian"
        layered = self.formation.spheres is not None or any(c.spheres for c in self.craft)
        if self.formation.spheres is not None and "radius_m" in self.formation.model_fields_set:
            problems.append(
                "formation.spheres: give formation.radius_m or formation.spheres, not both "
                "(the spheres set the radii)"
            )
        for i, c in enumerate(self.craft):
            if c.spheres is not None and c.radius_m is not None:
                problems.append(
                    f"craft[{i}].spheres: give craft[{i}].radius_m or craft[{i}].spheres, not "
                    "both (the spheres set the radii)"
                )
        if layered and not cartesian:
            key = "formation.spheres" if self.formation.spheres is not None else "craft.spheres"
            problems.append(f"{key}: sphere layouts need formation.model = 'cartesian'")
        from coulomb_formation.physics.electrostatics import layout_problems

        layouts = craft_spheres(self)
        for index, k, msg in layout_problems([spheres for _, spheres in layouts]):
            where = layouts[index][0] if k is None else f"{layouts[index][0]}[{k}]"
            problems.append(f"{where}: {msg}")
        act = self.actuation
        if act.kind == "potential":
            if not cartesian:
                problems.append(
                    "actuation.kind: 'potential' needs formation.model = 'cartesian' (the "
                    "reduced model has no craft positions for the capacitance)"
                )
            if self.plasma is None:
                problems.append(
                    "actuation.kind: 'potential' needs a [plasma] table (the currents the "
                    "emitters hold the potentials against)"
                )
        if isinstance(act.max_current_A, list) and len(act.max_current_A) != self.n_craft:
            problems.append(
                f"actuation.max_current_A: {self.n_craft} craft need one value or "
                f"{self.n_craft}, got {len(act.max_current_A)}"
            )
        if problems:  # formation.spheres is every craft's: its problems once
            raise ValueError("; ".join(dict.fromkeys(problems)))
        return self

    @pydantic.model_validator(mode="after")
    def _controller_settings(self) -> Scenario:
        try:
            self.controller_settings()
        except KeyError as exc:
            raise ValueError(f"controller.name: {exc.args[0]}") from None
        except pydantic.ValidationError as exc:
            from coulomb_formation.control import get_controller

            model = get_controller(self.controller.name).settings_model
            raise ValueError(
                format_errors(
                    exc, root=model, prefix="controller", extra_known=tuple(Controller.model_fields)
                )
            ) from None
        sample = self.controller.sample_s
        if sample > 0:
            for key, value in (
                ("output_dt_s", self.output_dt_s),
                ("duration_h", self.duration_h * 3600.0),
            ):
                if abs(value / sample - round(value / sample)) > 1e-9 * value / sample:
                    raise ValueError(
                        f"controller.sample_s: {key} ({value:g} s) must be a whole number of "
                        f"sampling periods ({sample:g} s)"
                    )
        return self

    @pydantic.model_validator(mode="after")
    def _dispersed_keys(self) -> Scenario:
        errors = []
        for key in self.dispersions:
            msg = self._dispersion_key_error(key)
            if msg:
                errors.append(f"dispersions.{key}: {msg}")
        if errors:
            raise ValueError("; ".join(errors))
        return self

    def _dispersion_key_error(self, key: str) -> str | None:
        if any(key == k or key.startswith(k + ".") for k in _STRUCTURAL_KEYS):
            return "cannot be dispersed (it selects code, not a number)"
        try:
            mapping = self.as_mapping()
        except (KeyError, pydantic.ValidationError):  # reported by _controller_settings
            mapping = self.model_dump(mode="python")
        try:
            node = get_key(mapping, key)
        except KeyPathError as exc:
            return "no such key in the scenario" + _closest_number_key(mapping, key, exc)
        if not _is_number(node):
            return f"not a number (a {type(node).__name__}): only numeric keys can be dispersed"
        return None

    @pydantic.model_validator(mode="after")
    def _model_and_controller_agree(self) -> Scenario:
        from coulomb_formation.control import get_controller

        n = self.n_craft
        if self.craft and self.formation.model != "cartesian":
            raise ValueError("craft: [[craft]] tables need formation.model = 'cartesian'")
        entry = get_controller(self.controller.name)
        if entry.output == "charges":
            charges = self.controller_settings().model_dump().get("charges_C")
            if charges is not None and len(charges) != n:
                raise ValueError(
                    f"controller.charges_C: {n} craft need {n} charges, got {len(charges)}"
                )
        elif n != 3:
            raise ValueError(
                f"controller.name: {self.controller.name!r} acts on the reduced state of three "
                f"craft, the scenario has {n}"
            )
        if self.disturbance.kind != "none" and n != 3:
            raise ValueError("disturbance.kind: acts on the two lengths of three craft")
        return self

    @pydantic.model_validator(mode="after")
    def _consistent(self) -> Scenario:
        """Rules across keys: output grid, and initial/target geometry against `limits`.

        Every centre distance of the initial state (``[[craft]]`` positions on the cartesian
        model) and of the target lies strictly between the contact distance
        (`contact_distances_m`) and ``limits.max_length_m``, and on the collinear model |theta|
        is below ``limits.max_abs_theta_deg``: a run that starts (or aims) at a fault is an
        input error.
        """
        problems = []
        duration_s = self.duration_h * 3600.0
        if self.output_dt_s > duration_s:
            problems.append(
                f"output_dt_s: {self.output_dt_s:g} s is longer than the duration "
                f"({duration_s:g} s = duration_h * 3600)"
            )
        elif duration_s / self.output_dt_s > MAX_OUTPUT_SAMPLES:
            problems.append(
                f"output_dt_s: {self.output_dt_s:g} s gives {duration_s / self.output_dt_s:.3g} "
                f"samples over duration_h; at most {MAX_OUTPUT_SAMPLES:.0e}"
            )
        contact = contact_distances_m(self)
        bound = self.limits.max_length_m
        theta_max = self.limits.max_abs_theta_deg
        tables: list[tuple[str, Any]] = [
            ("craft", self) if self.craft else ("initial", self.initial)
        ]
        if self.n_craft == 3:
            tables.append(("target", self.target))
        for table, state in tables:
            distances = (
                craft_pair_distances(state) if table == "craft" else pair_distances_of(state)
            )
            for pair, (keys, dist) in distances.items():
                where = " + ".join(keys if table == "craft" else (f"{table}.{k}" for k in keys))
                if dist <= contact[pair]:
                    problems.append(
                        f"{where}: craft {pair[0]} and {pair[1]} at {dist:g} m: the distance "
                        f"must exceed the contact distance {contact[pair]:g} m "
                        "(limits.min_distance_m, or the sum of the craft extents max |d_k| + R_k)"
                    )
                elif dist >= bound:
                    problems.append(
                        f"{where}: craft {pair[0]} and {pair[1]} at {dist:g} m: the distance "
                        f"must be below limits.max_length_m = {bound:g} m"
                    )
            singular = self.formation.model == "collinear" and table != "craft"
            if singular and abs(math.degrees(state.theta)) >= theta_max:
                problems.append(
                    f"{table}.theta: |{state.theta:g} rad| is not below "
                    f"limits.max_abs_theta_deg = {theta_max:g} deg (tan theta singularity)"
                )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def controller_settings(self) -> BaseModel:
        """The controller's settings, validated (strictly) by its registered model.

        Defaults are filled in; KeyError for an unknown controller name, pydantic's
        ValidationError for bad settings.
        """
        from coulomb_formation.control import get_controller

        entry = get_controller(self.controller.name)
        return entry.settings_model.model_validate(self.controller.settings(), strict=True)

    def as_mapping(self) -> dict[str, Any]:
        """The complete scenario as a nested mapping, defaults filled in (the controller's
        settings too; None for an optional key not given). Read a value with `value`."""
        data = self.model_dump(mode="python")
        data["controller"] = {
            "name": self.controller.name,
            "sample_s": self.controller.sample_s,
            **self.controller_settings().model_dump(mode="python"),
        }
        return data

    def value(self, key: str) -> Any:
        """The value at the dotted ``key`` (``"initial.l12"``, ``"controller.c"``): the one
        the scenario uses, default or given; `keys.KeyPathError` if there is no such key."""
        return get_key(self.as_mapping(), key)

    def to_toml(self) -> str:
        """The complete scenario as TOML (defaults included), valid as a scenario file."""
        data = _drop_none(self.as_mapping())
        if self.debye_from_plasma:
            del data["physics"]["debye_length_m"]  # from the plasma, again when read back
        if self.formation.spheres is not None and "radius_m" not in self.formation.model_fields_set:
            del data["formation"]["radius_m"]
        if not data["dispersions"]:
            del data["dispersions"]
        if not data.get("craft"):
            data.pop("craft", None)  # three craft from [initial]
        return tomli_w.dumps(data)


def _drop_none(value: Any) -> Any:
    """TOML has no null: leave unset optional keys out."""
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value


#: Craft pair (i, j) -> (the keys of a reduced state or target it follows from, the distance).
_COLLINEAR_PAIRS = {
    (1, 2): (("l12",), lambda s: s.l12),
    (1, 3): (("l12", "l23"), lambda s: s.l12 + s.l23),
    (2, 3): (("l23",), lambda s: s.l23),
}


def pair_distances_of(
    state: ReducedState | Target,
) -> dict[tuple[int, int], tuple[tuple[str, ...], float]]:
    """Centre distance of each craft pair of a collinear state and the keys it follows from, m:
    {(1, 2): (("l12",), l12), (1, 3): (("l12", "l23"), l12 + l23), (2, 3): (("l23",), l23)}."""
    return {pair: (keys, float(fn(state))) for pair, (keys, fn) in _COLLINEAR_PAIRS.items()}


def craft_pair_distances(
    scenario: Scenario,
) -> dict[tuple[int, int], tuple[tuple[str, ...], float]]:
    """Centre distances of every pair of the ``[[craft]]`` tables (cartesian model), m, and the
    keys they follow from: {(i, j): (("craft[i-1].position_m", "craft[j-1].position_m"), r)}."""
    out: dict[tuple[int, int], tuple[tuple[str, ...], float]] = {}
    for i, j in itertools.combinations(range(1, len(scenario.craft) + 1), 2):
        a, b = scenario.craft[i - 1].position_m, scenario.craft[j - 1].position_m
        keys = (f"craft[{i - 1}].position_m", f"craft[{j - 1}].position_m")
        out[(i, j)] = (keys, math.dist(a, b))
    return out


def craft_spheres(scenario: Scenario) -> list[tuple[str, list[tuple[list[float], float]]]]:
    """Each craft's spheres as (offset_m, radius_m) pairs, with the key that gives them:
    ``craft[i].spheres``, else ``formation.spheres``, else one sphere at the centre of radius
    ``craft[i].radius_m`` or ``formation.radius_m`` (the key named is then that radius)."""
    f = scenario.formation
    out = []
    tables: list[Craft | None] = list(scenario.craft) or [None] * scenario.n_craft
    for i, c in enumerate(tables):
        if c is not None and c.spheres is not None:
            out.append((f"craft[{i}].spheres", [(s.offset_m, s.radius_m) for s in c.spheres]))
        elif c is not None and c.radius_m is not None:
            out.append((f"craft[{i}].radius_m", [([0.0, 0.0, 0.0], c.radius_m)]))
        elif f.spheres is not None:
            out.append(("formation.spheres", [(s.offset_m, s.radius_m) for s in f.spheres]))
        else:
            out.append(("formation.radius_m", [([0.0, 0.0, 0.0], f.radius_m)]))
    return out


def sphere_radii_m(scenario: Scenario) -> list[float]:
    """The craft's sphere radii, m: ``[[craft]] radius_m``, else ``formation.radius_m``; for a
    craft of several spheres (``spheres``), its largest."""
    return [max(r for _, r in spheres) for _, spheres in craft_spheres(scenario)]


def contact_distances_m(scenario: Scenario) -> dict[tuple[int, int], float]:
    """Contact distance of each craft pair (i, j), 1-based, m: max(limits.min_distance_m,
    e_i + e_j), e_c = max_k (|d_k| + R_k) the extent of craft c's spheres (R_c for one sphere at
    the centre). Below it two spheres may overlap (or the keep-out distance is violated)."""
    from coulomb_formation.physics.electrostatics import craft_extents_m

    extents = craft_extents_m([spheres for _, spheres in craft_spheres(scenario)])
    floor = scenario.limits.min_distance_m
    return {
        (i, j): max(floor, extents[i - 1] + extents[j - 1])
        for i, j in itertools.combinations(range(1, len(extents) + 1), 2)
    }


def validate_scenario(data: dict[str, Any]) -> Scenario:
    """Validate a raw scenario mapping; ScenarioError names every key at fault."""
    try:
        return Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ScenarioError(format_errors(exc, root=Scenario)) from None
