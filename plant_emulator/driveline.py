"""Driveline model of the parallel-hybrid dry-DCT car (docs/DESIGN.md §2.1). Pure: no clock, no bus.

Bodies (nodes) and couplings::

    IN (J_in: engine + motor, parallel mode)
     ├─ clutch 1 (dry, Karnopp stick-slip) ─ S1 (J_s) ─ gear 1/3/5 (synchronizer) ─┐
     └─ clutch 2 (dry, Karnopp stick-slip) ─ S2 (J_s) ─ gear 2/4/6 (synchronizer) ─┴─ O (J_o)
    O ── drive shafts (k_o θ + c_o θ̇) ── W (J_v = m r_w² + J_wheels) ── road load

A locked clutch and an engaged gear are rigid constraints; rigidly connected nodes form a
*cluster* with one speed coordinate (node speed = ratio × cluster speed; the cluster holding O
uses ω_o). Each cluster's inertia is ``Σ J_n r_n²`` and its torque ``Σ r_n T_n`` (so with both
gears engaged and both clutches slipping the output cluster has
``J_t = J_o + J_s (i_1² + i_2²)``, docs/DESIGN.md §2.2's J_t plus the small output inertia J_o).
The control model of docs/DESIGN.md §2.2 — re-derived from §2.1, not the paper's eq. 1, whose entries mix
two referrals of J_a2,eq — is this model linearised in the inertia phase (checked in
``tests/test_plant_physics.py``).

Integration (fixed step, ``params.dt_s / params.substeps``), event-aware like Modelica's
``Rotational.Components.Clutch`` but on a fixed grid:

1. Locked clutches: the constraint torque needed to keep them locked is computed from the
   step's dynamics; above the static capacity (peak factor × dynamic capacity at zero slip)
   the clutch unlocks and slips in the direction of that torque.
2. Velocities are advanced: clusters without compliance explicitly (their torques are
   friction/source torques); the output cluster and the wheels implicitly through the drive
   shaft: trapezoidal (second order, no numerical damping of the shuffle mode) and, when the
   damper is stiff for the step (both shafts in neutral: only J_o on the output side),
   implicit in the damper so the step stays non-oscillatory for any J_o.
3. A slipping clutch whose slip crosses zero tentatively locks: the two clusters are merged
   with an angular-momentum-conserving impulse and the lock is kept only if the required
   torque is within the static capacity (otherwise the slip reverses). Each zero crossing
   gives at most one lock; a clutch that cannot hold never re-crosses, so there is no chatter.
   Synchronizer speed matching (cone friction) ends the same way.

Every work term is booked with the step's mid-point speeds and the merge impulses with their
exact kinetic-energy loss, so the discrete energy balance closes to rounding.

Hot path: a step in which no friction element slips (fixed gear, coasting in neutral) takes a
specialised, bit-identical fast path; the general path handles slipping clutches, cones and
events. Not modelled: engine stall / drag torque (engine torque is ``[0, T_max]``), dog-clutch
blocking under load (a gear disengages whatever the torque), clutch drag when open.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

from hevcan.fastinit import fast_init

from .actuators import ClutchActuator, TorqueActuator, friction_coefficient
from .params import GEAR_COUNT, PlantParams
from .sensors import RAD_S_TO_RPM, SensorModel, SensorReadings

__all__ = [
    "PlantInputs",
    "InitialState",
    "PlantTruth",
    "DrivelineMode",
    "DrivelineTorques",
    "Plant",
    "rhs",
    "TRUTH_FIELDS",
    "TRACE_TRUTH_FIELDS",
    "SYNC_NEUTRAL",
    "SYNC_PRESYNC",
    "SYNC_SYNC",
    "SYNC_ENGAGING",
    "SYNC_ENGAGED",
    "SYNC_DISENGAGING",
]

# synchronizer states (per shaft)
SYNC_NEUTRAL = "NEUTRAL"
SYNC_PRESYNC = "PRESYNC"  # sleeve travelling to the cone
SYNC_SYNC = "SYNC"  # cone friction matching the shaft speed to the gear
SYNC_ENGAGING = "ENGAGING"  # synchronous, sleeve passing the blocker (rigid, gear not reported yet)
SYNC_ENGAGED = "ENGAGED"
SYNC_DISENGAGING = "DISENGAGING"  # sleeve leaving the gear (still rigid, gear still reported)
_RIGID = (SYNC_ENGAGING, SYNC_ENGAGED, SYNC_DISENGAGING)
_REPORTED = (SYNC_ENGAGED, SYNC_DISENGAGING)  # states in which the TSS reports the gear

_IN, _S1, _S2, _O = 0, 1, 2, 3


@fast_init
@dataclass(frozen=True)
class PlantInputs:
    """What the ECUs ask of the plant in one step (physical units)."""

    engine_torque_request_nm: float
    motor_torque_request_nm: float
    clutch1_position_cmd_mm: float
    clutch2_position_cmd_mm: float
    shaft1_gear_target: int  # 0 = neutral, else 1, 3, 5
    shaft2_gear_target: int  # 0 = neutral, else 2, 4, 6


@dataclass
class InitialState:
    """Initial condition.

    Default (``coast=False``): ``gear`` engaged on its shaft, that shaft's clutch locked at full
    stroke, the other shaft in neutral (or ``preselected_gear`` engaged) with its clutch open and
    turning with the engine; engine speed = ``i_gear · ω_o``; actuator torques at the given values;
    with ``steady`` the drive shafts are pre-twisted to the steady-acceleration torque.
    ``coast=True``: both shafts neutral, both clutches open, engine at ``engine_speed_rpm``
    (default idle), car rolling at ``vehicle_speed_kmh``.
    """

    gear: int = 1
    vehicle_speed_kmh: float = 21.0
    engine_torque_nm: float = 0.0
    motor_torque_nm: float = 0.0
    coast: bool = False
    preselected_gear: int = 0
    engine_speed_rpm: float | None = None
    clutch_temp_c: float | None = None
    steady: bool = True


@dataclass(frozen=True)
class PlantTruth:
    """True plant state after a step (SI units)."""

    time_s: float
    engine_speed_rad_s: float
    motor_speed_rad_s: float
    input_shaft1_speed_rad_s: float
    input_shaft2_speed_rad_s: float
    output_shaft_speed_rad_s: float
    wheel_speed_rad_s: float
    vehicle_speed_m_s: float
    vehicle_accel_m_s2: float
    engine_torque_nm: float
    motor_torque_nm: float
    motor_torque_limit_nm: float
    clutch1_torque_nm: float  # transmitted torque, IN → shaft 1 (constraint torque when locked)
    clutch2_torque_nm: float
    clutch1_capacity_nm: float  # dynamic capacity μ n R_m F_n at the present slip
    clutch2_capacity_nm: float
    clutch1_position_mm: float
    clutch2_position_mm: float
    clutch1_locked: bool
    clutch2_locked: bool
    slip1_rad_s: float  # ω_in − ω_shaft1
    slip2_rad_s: float
    output_torque_nm: float  # drive-shaft torque T_o = k_o θ + c_o (ω_o − ω_w)
    shaft_twist_rad: float
    clutch_energy_j: float  # cumulative friction heat, both clutches
    clutch1_energy_j: float
    clutch2_energy_j: float
    clutch1_temp_c: float
    clutch2_temp_c: float
    clutch1_transitions: int  # lock + unlock events so far
    clutch2_transitions: int
    shaft1_gear: int  # engaged gear (as the TSS reports it), 0 while not engaged
    shaft2_gear: int
    shaft1_sync_state: str
    shaft2_sync_state: str
    shaft1_sync_refused: bool  # last engagement request refused (speed difference too high)
    shaft2_sync_refused: bool
    road_load_torque_nm: float
    # cumulative energy terms for the balance: work_in = Δ(kinetic + spring) + losses
    work_in_j: float  # ∫ (T_e + T_m) ω_in dt
    kinetic_energy_j: float  # ½ Σ J ω² (all bodies, now)
    spring_energy_j: float  # ½ k_o θ² (now)
    damping_loss_j: float  # ∫ c_o θ̇² dt
    road_load_work_j: float  # ∫ T_load ω_w dt (rolling + aero + grade)
    synchro_energy_j: float  # cone friction heat, both synchronizers


@dataclass(frozen=True)
class DrivelineMode:
    """Discrete mode for :func:`rhs`: rigidly engaged gear per shaft (0 = free), clutch locks."""

    shaft1_gear: int = 0
    shaft2_gear: int = 0
    clutch1_locked: bool = False
    clutch2_locked: bool = False


@dataclass(frozen=True)
class DrivelineTorques:
    """Torque inputs of :func:`rhs` (N·m). Clutch torques act IN → shaft and are ignored for a
    locked clutch (a constraint); synchronizer torques act on the shaft against its gear
    (``+`` slows a shaft that turns faster than ``i_k ω_o``)."""

    input_torque_nm: float
    clutch1_torque_nm: float = 0.0
    clutch2_torque_nm: float = 0.0
    sync1_torque_nm: float = 0.0
    sync2_torque_nm: float = 0.0
    sync1_gear: int = 0  # gear the synchronizer acts toward (needed for its ratio)
    sync2_gear: int = 0


# ----------------------------------------------------------------------------------------------
# topology of a mode
# ----------------------------------------------------------------------------------------------
class _Topo:
    """Clusters of one discrete mode (cached), with the step coefficients precomputed.

    ``root[n]``/``r[n]``: cluster of node n and the ratio node speed / cluster speed.
    ``co``: node-torque weights of the output cluster; ``others``: (root, weights, J) of the
    remaining clusters; ``cuts``: per locked clutch the nodes on its shaft side (weights, Σ J r²).
    """

    __slots__ = ("valid", "root", "r", "co", "j_o", "others", "cuts",
                 "theta_d", "g", "b_d0", "den_inv", "h_jo", "h_jv")

    def __init__(self, params: PlantParams, l1: bool, l2: bool, g1: int, g2: int, h: float = 0.0) -> None:
        j = (params.input_inertia_kg_m2, params.shaft_inertia_kg_m2, params.shaft_inertia_kg_m2,
             params.output_inertia_kg_m2)
        i1 = params.overall_ratio(g1) if g1 else 0.0
        i2 = params.overall_ratio(g2) if g2 else 0.0
        root = [_IN, _S1, _S2, _O]
        r = [1.0, 1.0, 1.0, 1.0]
        self.valid = not (l1 and l2 and g1 and g2)  # IN-S1-O-S2-IN loop: gear tie-up
        if g1:
            root[_S1], r[_S1] = _O, i1
        if g2:
            root[_S2], r[_S2] = _O, i2
        if l1 and g1:
            root[_IN], r[_IN] = _O, i1
            if l2 and not g2:
                root[_S2], r[_S2] = _O, i1
        elif l2 and g2:
            root[_IN], r[_IN] = _O, i2
            if l1:
                root[_S1], r[_S1] = _O, i2
        else:
            if l1:
                root[_S1] = _IN
            if l2:
                root[_S2] = _IN
        self.root = tuple(root)
        self.r = tuple(r)
        self.co = tuple(r[n] if root[n] == _O else 0.0 for n in range(4))
        self.j_o = sum(j[n] * r[n] * r[n] for n in range(4) if root[n] == _O)
        others = []
        for c in (_IN, _S1, _S2):
            if c in root:
                wts = tuple(r[n] if root[n] == c else 0.0 for n in range(4))
                others.append((c, wts, sum(j[n] * r[n] * r[n] for n in range(4) if root[n] == c)))
        self.others = tuple(others)
        # cut sets of the locked clutches: nodes on the shaft side of the clutch
        cuts = []
        for k, lk, gk in ((_S1, l1, g1), (_S2, l2, g2)):
            if not lk:
                continue
            if gk:
                side = [k, _O] + [m for m, gm in ((_S1, g1), (_S2, g2)) if gm and m != k]
            else:
                side = [k]
            wts = tuple(r[n] if n in side else 0.0 for n in range(4))
            cuts.append((k, root[k], wts, sum(j[n] * r[n] * r[n] for n in side), _O in side, 1.0 / r[k]))
        self.cuts = tuple(cuts)
        # drive-shaft step coefficients: T_o = k θ_mid + c (ϑ d1 + (1-ϑ) d0),
        # θ_mid = θ + h (d0 + d1)/4, d1 = d* - h T_o (1/J_o + 1/J_v)
        if h > 0.0:
            k_o, c_o = params.shaft_stiffness_nm_rad, params.shaft_damping_nm_s_rad
            jv = params.vehicle_inertia_kg_m2
            m_inv = 1.0 / self.j_o + 1.0 / jv
            self.theta_d = th_d = 0.5 if c_o * h * m_inv <= 1.0 else 1.0  # trapezoidal; implicit if stiff
            self.g = g = 0.25 * k_o * h + c_o * th_d
            self.b_d0 = 0.25 * k_o * h + c_o * (1.0 - th_d)
            self.den_inv = 1.0 / (1.0 + g * h * m_inv)
            self.h_jo = h / self.j_o
            self.h_jv = h / jv


def rhs(t: float, x: tuple[float, ...], u: DrivelineTorques, params: PlantParams,
        mode: DrivelineMode = DrivelineMode()) -> tuple[float, ...]:
    """Continuous-time right-hand side of the driveline in a fixed mode.

    ``x = (ω_in, ω_1, ω_2, ω_o, θ, ω_w)`` (rad/s, rad), consistent with the mode's constraints;
    returns ``ẋ``. ``t`` is unused (autonomous) but kept as the time argument of the contract.
    ``mode`` defaults to both shafts free and both clutches slipping. The stepped
    :class:`Plant` integrates exactly this model (same clusters, same torques); this function
    is for analysis (linearisation, reference integration), not the 1 ms hot path.
    """
    del t
    topo = _Topo(params, mode.clutch1_locked, mode.clutch2_locked, mode.shaft1_gear, mode.shaft2_gear)
    if not topo.valid:
        raise ValueError("both clutches locked with both gears engaged: tie-up")
    w_in, w1, w2, w_o, th, w_w = x
    tq = [u.input_torque_nm, 0.0, 0.0, 0.0]
    if not mode.clutch1_locked:
        tq[_IN] -= u.clutch1_torque_nm
        tq[_S1] += u.clutch1_torque_nm
    if not mode.clutch2_locked:
        tq[_IN] -= u.clutch2_torque_nm
        tq[_S2] += u.clutch2_torque_nm
    if u.sync1_torque_nm:
        tq[_S1] -= u.sync1_torque_nm
        tq[_O] += params.overall_ratio(u.sync1_gear) * u.sync1_torque_nm
    if u.sync2_torque_nm:
        tq[_S2] -= u.sync2_torque_nm
        tq[_O] += params.overall_ratio(u.sync2_gear) * u.sync2_torque_nm
    t_o = params.shaft_stiffness_nm_rad * th + params.shaft_damping_nm_s_rad * (w_o - w_w)
    t_load = params.road_load_torque_nm(w_w)
    acc = [0.0, 0.0, 0.0, 0.0]
    acc[_O] = (sum(cw * tq[n] for n, cw in enumerate(topo.co)) - t_o) / topo.j_o
    for c, wts, jc in topo.others:
        acc[c] = sum(cw * tq[n] for n, cw in enumerate(wts)) / jc
    d = [topo.r[n] * acc[topo.root[n]] for n in range(4)]
    return (d[0], d[1], d[2], d[3], w_o - w_w, (t_o - t_load) / params.vehicle_inertia_kg_m2)


# ----------------------------------------------------------------------------------------------
# the stepped plant
# ----------------------------------------------------------------------------------------------
def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


class _Synchro:
    """Synchronizer + shift sleeve of one input shaft (state machine; timers in seconds)."""

    __slots__ = ("shaft", "gears", "state", "gear", "timer", "refused", "refused_target")

    def __init__(self, shaft: int) -> None:
        self.shaft = shaft
        self.gears = tuple(g for g in range(1, GEAR_COUNT + 1) if (g % 2 == 1) == (shaft == 1))
        self.state = SYNC_NEUTRAL
        self.gear = 0
        self.timer = 0.0
        self.refused = False
        self.refused_target = 0


TRUTH_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(PlantTruth))
#: The fields :meth:`Plant.trace_values` returns, in its order.
TRACE_TRUTH_FIELDS: tuple[str, ...] = (
    "time_s", "engine_speed_rad_s", "input_shaft1_speed_rad_s", "input_shaft2_speed_rad_s", "wheel_speed_rad_s",
    "vehicle_speed_m_s", "vehicle_accel_m_s2", "engine_torque_nm", "motor_torque_nm", "clutch1_torque_nm",
    "clutch2_torque_nm", "clutch1_position_mm", "clutch2_position_mm", "clutch1_locked", "clutch2_locked",
    "slip1_rad_s", "slip2_rad_s", "output_torque_nm", "clutch_energy_j", "clutch1_temp_c", "clutch2_temp_c",
    "shaft1_gear", "shaft2_gear",
)


class Plant:
    """Stepped plant: actuators → driveline → sensors. Deterministic for a given seed.

    ``step(t_s, u)`` advances exactly ``params.dt_s`` from time ``t_s``.
    """

    def __init__(self, params: PlantParams, initial: InitialState, seed: int = 0) -> None:
        self.params = p = params
        self._h = p.dt_s / p.substeps
        self._nsub = p.substeps
        self._dt = p.dt_s
        self._rw_dt = p.wheel_radius_m / p.dt_s
        self._rw_kmh = p.wheel_radius_m * 3.6
        self._rw = p.wheel_radius_m
        self._j = (p.input_inertia_kg_m2, p.shaft_inertia_kg_m2, p.shaft_inertia_kg_m2, p.output_inertia_kg_m2)
        self._jv = p.vehicle_inertia_kg_m2
        self._k = p.shaft_stiffness_nm_rad
        self._c = p.shaft_damping_nm_s_rad
        self._nr = p.clutch_friction_faces * p.clutch_mean_radius_m
        self._ratio = (0.0,) + tuple(p.overall_ratio(g) for g in range(1, GEAR_COUNT + 1))
        sa, ca = math.sin(p.grade_rad), math.cos(p.grade_rad)
        self._load_const = p.wheel_radius_m * p.vehicle_mass_kg * p.gravity_m_s2 * sa
        self._load_roll = p.wheel_radius_m * p.vehicle_mass_kg * p.gravity_m_s2 * p.rolling_resistance * ca
        self._roll_eps = p.rolling_resistance_speed_eps_m_s / p.wheel_radius_m  # at the wheel, rad/s
        self._load_aero = p.wheel_radius_m**3 * 0.5 * p.air_density_kg_m3 * p.drag_coefficient * p.frontal_area_m2
        self._topos: dict[tuple[bool, bool, int, int], _Topo] = {}
        self._cur_topo: _Topo | None = None  # topology of the present mode (None = recompute)
        self._te_max = p.engine_torque_max_nm
        self._tm_max = p.motor_torque_max_nm
        self._p_max = p.motor_power_max_w
        self._map = (p.clutch_kiss_point_mm, 1.0 / (p.clutch_full_stroke_mm - p.clutch_kiss_point_mm),
                     p.clutch_force_full_n, p.clutch_linear_fraction, 1.0 - p.clutch_linear_fraction)
        self._mu_slip = (p.clutch_mu_slip_gain, 1.0 / p.clutch_mu_slip_ref_rad_s)
        self._mu0_nr = p.clutch_friction_coefficient * p.clutch_friction_faces * p.clutch_mean_radius_m
        self._mu_kt = p.clutch_mu_temp_coeff_per_k
        self._mu_tref = p.clutch_mu_temp_ref_c
        self._mu_fmin = p.clutch_mu_temp_factor_min
        self._mu_fmax = p.clutch_mu_temp_factor_max
        self._peak = p.clutch_static_peak_factor
        self._cone = p.synchro_cone_torque_nm
        self._cool_h = p.clutch_cooling_w_k
        self._cth_inv = 1.0 / p.clutch_heat_capacity_j_k
        self._tamb = p.ambient_temp_c
        self._fast = True  # passive (no slipping friction) fast path (tests switch it off to compare)
        self._sensors = SensorModel(p, seed)
        self._syn = (_Synchro(1), _Synchro(2))
        self._friction_scale = [1.0, 1.0]
        self._locked = [False, False]
        self._dir = [0.0, 0.0]  # slip direction of a slipping clutch
        self._transitions = [0, 0]
        self._tc = [0.0, 0.0]  # transmitted clutch torques of the last step
        self._cap = [0.0, 0.0]
        self._heat = [0.0, 0.0]
        self._sync_heat = 0.0
        temp0 = p.clutch_initial_temp_c if initial.clutch_temp_c is None else initial.clutch_temp_c
        self._temp = [temp0, temp0]
        self._work_in = self._damp = self._road = 0.0
        self._accel = 0.0
        self._t_load = 0.0
        self._t = 0.0
        self._truth: PlantTruth | None = None
        self._init_state(initial)

    # --- initial state ---------------------------------------------------------------------
    def _init_state(self, ini: InitialState) -> None:
        p = self.params
        ww = ini.vehicle_speed_kmh / 3.6 / p.wheel_radius_m
        self._ww = ww
        wo = ww
        te = min(max(ini.engine_torque_nm, 0.0), p.engine_torque_max_nm)
        tm = max(-p.motor_torque_max_nm, min(p.motor_torque_max_nm, ini.motor_torque_nm))
        if ini.coast:
            w_in = (p.idle_speed_rpm if ini.engine_speed_rpm is None else ini.engine_speed_rpm) / RAD_S_TO_RPM
            self._w = [w_in, w_in, w_in, wo]
            self._clutch = [ClutchActuator(p, 0.0), ClutchActuator(p, 0.0)]
            self._th = 0.0
        else:
            g = ini.gear
            k = p.shaft_of_gear(g)
            i = self._ratio[g]
            w_in = i * wo
            self._w = [w_in, w_in, w_in, wo]
            syn = self._syn[k - 1]
            syn.state, syn.gear = SYNC_ENGAGED, g
            self._locked[k - 1] = True
            pos = [0.0, 0.0]
            pos[k - 1] = p.clutch_full_stroke_mm
            self._clutch = [ClutchActuator(p, pos[0]), ClutchActuator(p, pos[1])]
            j_tot = self._jv + p.output_inertia_kg_m2 + i * i * (p.input_inertia_kg_m2 + p.shaft_inertia_kg_m2)
            if ini.preselected_gear:
                gp = ini.preselected_gear
                kp = p.shaft_of_gear(gp)
                if kp == k:
                    raise ValueError("preselected gear must be on the other shaft")
                other = self._syn[kp - 1]
                other.state, other.gear = SYNC_ENGAGED, gp
                self._w[kp] = self._ratio[gp] * wo
                j_tot += self._ratio[gp] ** 2 * p.shaft_inertia_kg_m2
            self._th = 0.0
            if ini.steady:
                t_load = self._road_load(ww)
                alpha = (i * (te + tm) - t_load) / j_tot
                self._th = (t_load + self._jv * alpha) / self._k
        self._engine = TorqueActuator(p.engine_torque_tau_s, te)
        self._motor = TorqueActuator(p.motor_torque_tau_s, tm)
        self._tm_limit = self._motor_limit(w_in)
        for k in (0, 1):
            self._cap[k] = self._capacity(k, 0.0)
        self._t_load = self._road_load(ww)
        self._t_o = self._k * self._th
        self._cur_topo = None

    # --- helpers ---------------------------------------------------------------------------
    def _road_load(self, ww: float) -> float:
        """Road-load torque at the wheels (same formula as ``PlantParams.road_load_torque_nm``)."""
        if ww >= self._roll_eps:
            return self._load_const + self._load_roll + self._load_aero * ww * ww
        if ww <= -self._roll_eps:
            return self._load_const - self._load_roll - self._load_aero * ww * ww
        return self._load_const + self._load_roll * ww / self._roll_eps + self._load_aero * ww * abs(ww)

    def _motor_limit(self, w: float) -> float:
        p = self.params
        aw = abs(w)
        if aw * p.motor_torque_max_nm > p.motor_power_max_w:
            return p.motor_power_max_w / aw
        return p.motor_torque_max_nm

    def _capacity(self, k: int, slip: float) -> float:
        f = self.params.clutch_clamp_force_n(self._clutch[k].position_mm)
        if f <= 0.0:
            return 0.0
        return friction_coefficient(self.params, slip, self._temp[k], self._friction_scale[k]) * self._nr * f

    def _topo(self) -> _Topo:
        s1, s2 = self._syn
        key = (self._locked[0], self._locked[1],
               s1.gear if s1.state in _RIGID else 0, s2.gear if s2.state in _RIGID else 0)
        topo = self._topos.get(key)
        if topo is None:
            topo = self._topos[key] = _Topo(self.params, *key, h=self._h)
        self._cur_topo = topo
        return topo

    # --- synchronizer state machines ------------------------------------------------------------
    def _update_synchros(self, u: PlantInputs, h: float) -> None:
        p = self.params
        w = self._w
        for k, target in ((0, u.shaft1_gear_target), (1, u.shaft2_gear_target)):
            syn = self._syn[k]
            if target and target not in syn.gears:
                continue  # a gear this shaft does not carry: command ignored
            if syn.refused and target != syn.refused_target:
                syn.refused = False
            st = syn.state
            if st == SYNC_NEUTRAL:
                if target and not syn.refused:
                    syn.state, syn.gear, syn.timer = SYNC_PRESYNC, target, p.synchro_presync_time_s
                else:
                    syn.gear = 0
            elif st == SYNC_PRESYNC:
                if target != syn.gear:
                    syn.state, syn.gear = SYNC_NEUTRAL, 0
                else:
                    syn.timer -= h
                    if syn.timer <= 1e-12:
                        dw = w[k + 1] - self._ratio[syn.gear] * w[_O]
                        if abs(dw) > p.synchro_max_speed_diff_rad_s:
                            syn.state, syn.refused, syn.refused_target, syn.gear = SYNC_NEUTRAL, True, target, 0
                        else:
                            syn.state = SYNC_SYNC
            elif st == SYNC_SYNC:
                if target != syn.gear:
                    syn.state, syn.gear = SYNC_NEUTRAL, 0
            elif st == SYNC_ENGAGING:
                if target != syn.gear:
                    syn.state, syn.timer = SYNC_DISENGAGING, p.synchro_disengage_time_s
                else:
                    syn.timer -= h
                    if syn.timer <= 1e-12:
                        syn.state = SYNC_ENGAGED
            elif st == SYNC_ENGAGED:
                if target != syn.gear:
                    syn.state, syn.timer = SYNC_DISENGAGING, p.synchro_disengage_time_s
            elif st == SYNC_DISENGAGING:
                syn.timer -= h
                if syn.timer <= 1e-12:
                    syn.state, syn.gear = SYNC_NEUTRAL, 0
        self._cur_topo = None

    # --- one fixed step of the mechanics ---------------------------------------------------
    def _solve(self, topo: _Topo, tq: Sequence[float], h: float):
        """Advance speeds by ``h`` in ``topo`` with node torques ``tq`` (not applied).

        Returns (new cluster speeds [4], new ω_w, T_o of the step, required torques of the
        locked clutches {shaft: T}).
        """
        w = self._w
        tq0, tq1, tq2, tq3 = tq
        # output cluster + wheels through the drive shaft (trapezoidal spring, implicit damper)
        c0, c1, c2, c3 = topo.co
        t_oc = c0 * tq0 + c1 * tq1 + c2 * tq2 + c3 * tq3
        wo, ww = w[3], self._ww
        d0 = wo - ww
        wo_p = wo + topo.h_jo * t_oc
        ww_p = ww - topo.h_jv * self._t_load
        t_o = (self._k * self._th + topo.b_d0 * d0 + topo.g * (wo_p - ww_p)) * topo.den_inv
        wo_new = wo_p - topo.h_jo * t_o
        new = [0.0, 0.0, 0.0, wo_new]
        acc = [0.0, 0.0, 0.0, (wo_new - wo) / h]
        for root, (c0, c1, c2, c3), jc in topo.others:
            a = (c0 * tq0 + c1 * tq1 + c2 * tq2 + c3 * tq3) / jc
            acc[root] = a
            new[root] = w[root] + h * a
        req = {}
        for kk, root, (c0, c1, c2, c3), jb, has_o, rk_inv in topo.cuts:
            s = jb * acc[root] - (c0 * tq0 + c1 * tq1 + c2 * tq2 + c3 * tq3)
            if has_o:
                s += t_o
            req[kk] = s * rk_inv
        return new, ww_p + topo.h_jv * t_o, t_o, req

    def _node_torques(self, t_in: float, tsync: tuple[float, float], ts_ratio: tuple[float, float]) -> list[float]:
        tq = [t_in, 0.0, 0.0, 0.0]
        for k in (0, 1):
            if not self._locked[k]:
                tc = self._dir[k] * self._cap[k]
                tq[_IN] -= tc
                tq[k + 1] += tc
            if tsync[k]:
                tq[k + 1] -= tsync[k]
                tq[_O] += ts_ratio[k] * tsync[k]
        return tq

    def _kinetic(self, w: list[float], ww: float) -> float:
        j = self._j
        return 0.5 * (j[0] * w[0] ** 2 + j[1] * w[1] ** 2 + j[2] * w[2] ** 2 + j[3] * w[3] ** 2 + self._jv * ww * ww)

    def _substep(self, u: PlantInputs, h: float) -> None:
        """One fixed step ``h`` (hot path: plain floats, unrolled over the two clutches)."""
        w = self._w
        locked = self._locked
        dirs = self._dir
        # --- actuators ------------------------------------------------------------------------
        # an actuator at rest on its command (not stuck, step constants for this h) is not
        # stepped: its step would return the position / torque unchanged
        c1, c2 = self._clutch
        cmd = u.clutch1_position_cmd_mm
        x1 = c1.position_mm
        if not (x1 == cmd and c1.stuck_at_mm is None and c1._h == h):
            x1 = c1.step(cmd, h)
        cmd = u.clutch2_position_cmd_mm
        x2 = c2.position_mm
        if not (x2 == cmd and c2.stuck_at_mm is None and c2._h == h):
            x2 = c2.step(cmd, h)
        eng = self._engine
        te_req = u.engine_torque_request_nm
        te = eng.torque_nm
        if not (te == te_req and 0.0 <= te_req <= self._te_max and eng._h == h):
            te = eng.step(te_req, 0.0, self._te_max, h)
        w_in = w[0]
        aw = w_in if w_in >= 0.0 else -w_in
        lim = self._tm_max if aw * self._tm_max <= self._p_max else self._p_max / aw
        self._tm_limit = lim
        mot = self._motor
        tm_req = u.motor_torque_request_nm
        tm = mot.torque_nm
        if not (tm == tm_req and -lim <= tm_req <= lim and mot._h == h):
            tm = mot.step(tm_req, -lim, lim, h)
        t_in = te + tm
        # --- synchronizers (state machine only when something is to do) -----------------------
        s1, s2 = self._syn
        g1t, g2t = u.shaft1_gear_target, u.shaft2_gear_target
        if not ((s1.state == SYNC_ENGAGED and g1t == s1.gear) or (s1.state == SYNC_NEUTRAL and g1t == 0)) or \
                not ((s2.state == SYNC_ENGAGED and g2t == s2.gear) or (s2.state == SYNC_NEUTRAL and g2t == 0)):
            self._update_synchros(u, h)
        elif self._fast and self._passive_step(t_in, x1, x2, h):
            return
        # --- clutch capacities: dynamic at the present slip, static at zero slip ---------------
        slip1 = w_in - w[1]
        slip2 = w_in - w[2]
        cap = self._cap
        kp, span_inv, ff, lin, cub = self._map
        gs, sref_inv = self._mu_slip
        if x1 > kp:
            s = (x1 - kp) * span_inv
            base = self._mu_temp(self._temp[0]) * self._friction_scale[0] * ff * (lin * s + cub * s * s * s)
            scap1 = self._peak * base
            cap[0] = cap1 = base * (1.0 + gs * math.tanh((slip1 if slip1 >= 0.0 else -slip1) * sref_inv))
        else:
            cap[0] = cap1 = scap1 = 0.0
        if x2 > kp:
            s = (x2 - kp) * span_inv
            base = self._mu_temp(self._temp[1]) * self._friction_scale[1] * ff * (lin * s + cub * s * s * s)
            scap2 = self._peak * base
            cap[1] = cap2 = base * (1.0 + gs * math.tanh((slip2 if slip2 >= 0.0 else -slip2) * sref_inv))
        else:
            cap[1] = cap2 = scap2 = 0.0
        scap = (scap1, scap2)
        if not locked[0] and dirs[0] == 0.0:
            dirs[0] = _sign(slip1)
        if not locked[1] and dirs[1] == 0.0:
            dirs[1] = _sign(slip2)
        # --- synchronizer cone torques ---------------------------------------------------------
        ts1 = ts2 = 0.0
        i_s1 = i_s2 = 0.0
        if s1.state == SYNC_SYNC:
            i_s1 = self._ratio[s1.gear]
            ts1 = self._cone * _sign(w[1] - i_s1 * w[3])
        if s2.state == SYNC_SYNC:
            i_s2 = self._ratio[s2.gear]
            ts2 = self._cone * _sign(w[2] - i_s2 * w[3])
        tsync = (ts1, ts2)
        ts_ratio = (i_s1, i_s2)
        # --- mode iteration: unlock clutches whose required torque exceeds the static capacity -
        ww_old = self._ww
        self._t_load = t_load = self._road_load(ww_old)
        for _ in range(3):
            topo = self._cur_topo or self._topo()
            tq0, tq1, tq2, tq3 = t_in, -ts1, -ts2, i_s1 * ts1 + i_s2 * ts2
            if not locked[0]:
                tc = dirs[0] * cap1
                tq0 -= tc
                tq1 += tc
            if not locked[1]:
                tc = dirs[1] * cap2
                tq0 -= tc
                tq2 += tc
            tq = (tq0, tq1, tq2, tq3)
            new, ww_new, t_o, req = self._solve(topo, tq, h)
            if not req:
                break
            worst, worst_k = 1.0, -1
            for kk, treq in req.items():
                sc = scap[kk - 1]
                ratio = (treq if treq >= 0.0 else -treq) / sc if sc > 0.0 else (math.inf if treq else 0.0)
                if ratio > worst:
                    worst, worst_k = ratio, kk - 1
            if worst_k < 0:
                break
            locked[worst_k] = False
            self._cur_topo = None
            dirs[worst_k] = _sign(req[worst_k + 1])
            self._transitions[worst_k] += 1
        # --- apply: node speeds, energy terms with mid-point speeds --------------------------
        root, r = topo.root, topo.r
        w_new = [r[0] * new[root[0]], r[1] * new[root[1]], r[2] * new[root[2]], r[3] * new[root[3]]]
        wm0 = 0.5 * (w_in + w_new[0])
        wm1 = 0.5 * (w[1] + w_new[1])
        wm2 = 0.5 * (w[2] + w_new[2])
        wm3 = 0.5 * (w[3] + w_new[3])
        self._work_in += t_in * wm0 * h
        self._road += t_load * 0.5 * (ww_old + ww_new) * h
        d0 = w[3] - ww_old
        d1 = w_new[3] - ww_new
        dm = 0.5 * (d0 + d1)
        th_d = topo.theta_d
        self._damp += self._c * (th_d * d1 + (1.0 - th_d) * d0) * dm * h
        self._th += h * dm
        tc_out = self._tc
        q1 = q2 = 0.0
        if locked[0]:
            tc_out[0] = req.get(1, 0.0)
        else:
            tc_out[0] = tc = dirs[0] * cap1
            q1 = tc * (wm0 - wm1) * h
        if locked[1]:
            tc_out[1] = req.get(2, 0.0)
        else:
            tc_out[1] = tc = dirs[1] * cap2
            q2 = tc * (wm0 - wm2) * h
        if ts1:
            self._sync_heat += ts1 * (wm1 - i_s1 * wm3) * h
        if ts2:
            self._sync_heat += ts2 * (wm2 - i_s2 * wm3) * h
        self._w = w = w_new
        self._ww = ww_new
        self._t_o = self._k * self._th + self._c * d1  # state value k θ + c (ω_o - ω_w)
        # --- events: slip zero crossings (tentative lock), end of synchronizer cone phase ------
        if not locked[0]:
            s_new = w[0] - w[1]
            if cap1 <= 0.0:
                dirs[0] = _sign(s_new)
            elif dirs[0] == 0.0 or s_new * dirs[0] <= 0.0:
                q1 += self._try_lock(0, t_in, tsync, ts_ratio, scap, h, s_new)
        if not locked[1]:
            s_new = w[0] - w[2]
            if cap2 <= 0.0:
                dirs[1] = _sign(s_new)
            elif dirs[1] == 0.0 or s_new * dirs[1] <= 0.0:
                q2 += self._try_lock(1, t_in, tsync, ts_ratio, scap, h, s_new)
        if ts1 or s1.state == SYNC_SYNC:
            dw = self._w[1] - i_s1 * self._w[3]
            if -1e-9 < dw < 1e-9 or dw * ts1 <= 0.0:
                self._sync_heat += self._try_sync(0, i_s1)
        if ts2 or s2.state == SYNC_SYNC:
            dw = self._w[2] - i_s2 * self._w[3]
            if -1e-9 < dw < 1e-9 or dw * ts2 <= 0.0:
                self._sync_heat += self._try_sync(1, i_s2)
        # --- thermal model -----------------------------------------------------------------------
        temp = self._temp
        heat = self._heat
        heat[0] += q1
        heat[1] += q2
        gh, cinv, tamb = self._cool_h * h, self._cth_inv, self._tamb
        temp[0] += (q1 - gh * (temp[0] - tamb)) * cinv
        temp[1] += (q2 - gh * (temp[1] - tamb)) * cinv

    def _passive_step(self, t_in: float, x1: float, x2: float, h: float) -> bool:
        """Fast path of :meth:`_substep` when no friction element slips: every clutch is locked
        or open (at or below the kiss point) and no synchronizer cone is active — fixed gear,
        coasting in neutral, a preselected gear with its clutch open.

        The same equations as the general path specialised to zero friction torques (the tests
        check the results are bit-identical). Returns ``False`` without touching the state when
        it does not apply or when a locked clutch would break loose (the general path then
        handles the event).
        """
        topo = self._cur_topo
        if topo is None:
            return False
        kp, span_inv, ff, lin, cub = self._map
        locked = self._locked
        base1 = base2 = 0.0
        # (_mu_temp and the forward-rolling branch of _road_load written out: the same operations)
        if locked[0]:
            if x1 > kp:
                s = (x1 - kp) * span_inv
                f = 1.0 + self._mu_kt * (self._temp[0] - self._mu_tref)
                if f < self._mu_fmin:
                    f = self._mu_fmin
                elif f > self._mu_fmax:
                    f = self._mu_fmax
                base1 = (self._mu0_nr * f) * self._friction_scale[0] * ff * (lin * s + cub * s * s * s)
        elif x1 > kp:
            return False
        if locked[1]:
            if x2 > kp:
                s = (x2 - kp) * span_inv
                f = 1.0 + self._mu_kt * (self._temp[1] - self._mu_tref)
                if f < self._mu_fmin:
                    f = self._mu_fmin
                elif f > self._mu_fmax:
                    f = self._mu_fmax
                base2 = (self._mu0_nr * f) * self._friction_scale[1] * ff * (lin * s + cub * s * s * s)
        elif x2 > kp:
            return False
        w = self._w
        ww = self._ww
        if ww >= self._roll_eps:
            t_load = self._load_const + self._load_roll + self._load_aero * ww * ww
        else:
            t_load = self._road_load(ww)
        wo = w[3]
        d0 = wo - ww
        h_jo = topo.h_jo
        wo_p = wo + h_jo * (topo.co[0] * t_in)
        ww_p = ww - topo.h_jv * t_load
        t_o = (self._k * self._th + topo.b_d0 * d0 + topo.g * (wo_p - ww_p)) * topo.den_inv
        wo_new = wo_p - h_jo * t_o
        new = [w[0], w[1], w[2], wo_new]
        acc = [0.0, 0.0, 0.0, (wo_new - wo) / h]
        for root, wts, jc in topo.others:
            if wts[0]:
                acc[root] = a = (wts[0] * t_in) / jc
                new[root] = w[root] + h * a
        req1 = req2 = 0.0
        peak = self._peak
        for kk, root, _wts, jb, has_o, rk_inv in topo.cuts:
            treq = (jb * acc[root] + t_o) * rk_inv if has_o else (jb * acc[root]) * rk_inv
            if kk == 1:
                if (treq if treq >= 0.0 else -treq) > peak * base1:
                    return False
                req1 = treq
            else:
                if (treq if treq >= 0.0 else -treq) > peak * base2:
                    return False
                req2 = treq
        # apply
        ww_new = ww_p + topo.h_jv * t_o
        roots, r = topo.root, topo.r
        w0n = r[0] * new[roots[0]]
        w1n = r[1] * new[roots[1]]
        w2n = r[2] * new[roots[2]]
        self._work_in += t_in * (0.5 * (w[0] + w0n)) * h
        self._road += t_load * 0.5 * (ww + ww_new) * h
        d1 = wo_new - ww_new
        dm = 0.5 * (d0 + d1)
        th_d = topo.theta_d
        self._damp += self._c * (th_d * d1 + (1.0 - th_d) * d0) * dm * h
        self._th += h * dm
        self._w = [w0n, w1n, w2n, wo_new]
        self._ww = ww_new
        self._t_load = t_load
        self._t_o = self._k * self._th + self._c * d1
        cap, tc, dirs = self._cap, self._tc, self._dir
        cap[0], cap[1] = base1, base2
        tc[0], tc[1] = req1, req2
        if not locked[0]:
            sl = w0n - w1n
            dirs[0] = 1.0 if sl > 0.0 else (-1.0 if sl < 0.0 else 0.0)
        if not locked[1]:
            sl = w0n - w2n
            dirs[1] = 1.0 if sl > 0.0 else (-1.0 if sl < 0.0 else 0.0)
        temp = self._temp
        gh, cinv, tamb = self._cool_h * h, self._cth_inv, self._tamb
        temp[0] -= gh * (temp[0] - tamb) * cinv
        temp[1] -= gh * (temp[1] - tamb) * cinv
        return True

    def _mu_temp(self, temp_c: float) -> float:
        """``μ0 · f_T(temp) · n · R_m`` (the slip factor is applied by the caller)."""
        f = 1.0 + self._mu_kt * (temp_c - self._mu_tref)
        if f < self._mu_fmin:
            f = self._mu_fmin
        elif f > self._mu_fmax:
            f = self._mu_fmax
        return self._mu0_nr * f

    def _merge(self, topo: _Topo, node_a: int, node_b: int, ratio_b: float):
        """Momentum-conserving merge making ``ω_a = ratio_b·ω_b`` (new speed list) or ``None``."""
        ra, rb = topo.r[node_a], topo.r[node_b] * ratio_b
        ca, cb = topo.root[node_a], topo.root[node_b]
        if ca == cb:
            return None  # already rigidly connected: a loop
        j = {}
        j[_O] = topo.j_o
        for root, _mem, jc in topo.others:
            j[root] = jc
        w = self._w
        wa, wb = w[ca] if ca != _O else w[_O], w[cb] if cb != _O else w[_O]
        # root speeds: root node speed equals cluster speed (its ratio is 1)
        imp = (ra * wa - rb * wb) / (ra * ra / j[ca] + rb * rb / j[cb])
        roots = [w[0], w[1], w[2], w[3]]
        roots[ca] = wa - ra * imp / j[ca]
        roots[cb] = wb + rb * imp / j[cb]
        return [topo.r[n] * roots[topo.root[n]] for n in range(4)]

    def _try_lock(self, k: int, t_in: float, tsync, ts_ratio, scap, h: float, s_new: float) -> float:
        """Tentatively lock slipping clutch ``k`` at a slip zero crossing; returns the merge loss."""
        old_topo = self._topo()
        w_merged = self._merge(old_topo, _IN, k + 1, 1.0)
        if w_merged is None:
            self._dir[k] = _sign(s_new)
            return 0.0
        self._locked[k] = True
        new_topo = self._topo()
        if not new_topo.valid:
            self._locked[k] = False
            self._cur_topo = None
            self._dir[k] = _sign(s_new)
            return 0.0
        w_old = self._w
        self._w = w_merged
        tq = self._node_torques(t_in, tsync, ts_ratio)
        _new, _ww, _to, req = self._solve(new_topo, tq, h)
        treq = req[k + 1]
        if abs(treq) <= scap[k]:
            self._transitions[k] += 1
            self._dir[k] = 0.0
            return self._kinetic(w_old, self._ww) - self._kinetic(w_merged, self._ww)
        # cannot hold: reverse the slip, no lock
        self._w = w_old
        self._locked[k] = False
        self._cur_topo = None
        self._dir[k] = _sign(s_new) if s_new != 0.0 else _sign(treq)
        return 0.0

    def _try_sync(self, k: int, i_s: float) -> float:
        """End of cone phase: merge shaft ``k`` with its gear; returns the merge loss."""
        topo = self._topo()
        w_merged = self._merge(topo, k + 1, _O, i_s)
        if w_merged is None:
            return 0.0
        syn = self._syn[k]
        syn.state, syn.timer = SYNC_ENGAGING, self.params.synchro_engage_time_s
        if not self._topo().valid:
            syn.state = SYNC_SYNC
            self._cur_topo = None
            return 0.0
        loss = self._kinetic(self._w, self._ww) - self._kinetic(w_merged, self._ww)
        self._w = w_merged
        return loss

    # --- public API -------------------------------------------------------------------------
    def step(self, t_s: float, u: PlantInputs) -> None:
        """Advance exactly ``params.dt_s`` from ``t_s`` with inputs ``u`` held over the step."""
        ww0 = self._ww
        if self._nsub == 1:
            self._substep(u, self._h)
        else:
            for _ in range(self._nsub):
                self._substep(u, self._h)
        self._accel = self._rw_dt * (self._ww - ww0)
        self._t = t_s + self._dt
        self._truth = None

    def step_actuators(self, u: PlantInputs) -> None:
        """Advance only the actuators ``params.dt_s`` toward ``u``; the driveline stays where it is.

        The clutch actuators and the engine and motor torque sources move as in :meth:`step`
        (same substeps, the motor limit at the present input speed); speeds, shaft twist,
        synchronisers, lock states, temperatures and the plant time do not change. This is the
        emulator's start-up hold: the ECUs' hardware follows its commands while the car is held
        at scenario time 0. The clutch capacities are re-evaluated at the present slip, so
        :meth:`truth` reports what the moved clutches can carry."""
        h = self._h
        c1, c2 = self._clutch
        lim = self._tm_limit = self._motor_limit(self._w[0])
        for _ in range(self._nsub):
            c1.step(u.clutch1_position_cmd_mm, h)
            c2.step(u.clutch2_position_cmd_mm, h)
            self._engine.step(u.engine_torque_request_nm, 0.0, self._te_max, h)
            self._motor.step(u.motor_torque_request_nm, -lim, lim, h)
        w = self._w
        self._cap[0] = self._capacity(0, w[0] - w[1])
        self._cap[1] = self._capacity(1, w[0] - w[2])
        self._truth = None

    def sensors(self) -> SensorReadings:
        """Sensor readings now (CAN units, DBC-quantised, with noise and sensor faults)."""
        return self._sensors.measure_values(self.sensor_values())

    def sensor_values(self) -> tuple:
        """The true values the sensors measure now, in CAN units, in ``SENSOR_NAMES`` order."""
        w = self._w
        s1, s2 = self._syn
        w_in_rpm = w[0] * RAD_S_TO_RPM
        v_kmh = self._ww * self._rw_kmh
        return (
            w_in_rpm, self._engine.torque_nm, w_in_rpm, self._motor.torque_nm, self._tm_limit,
            v_kmh, v_kmh, v_kmh, v_kmh,
            self._clutch[0].position_mm, self._clutch[1].position_mm,
            self._clutch[0].stuck_at_mm is not None, self._clutch[1].stuck_at_mm is not None,
            w[1] * RAD_S_TO_RPM, w[2] * RAD_S_TO_RPM,
            s1.gear if s1.state in _REPORTED else 0,
            s2.gear if s2.state in _REPORTED else 0,
        )

    def sensor_reader(self, fields: Sequence[str]) -> Callable[[], tuple] | None:
        """``read()`` → the readings of ``fields`` (``SensorReadings`` names) that :meth:`sensors`
        would give now, computing only those; ``None`` if the sensors draw noise (see
        :meth:`SensorModel.field_reader <plant_emulator.sensors.SensorModel.field_reader>`)."""
        return self._sensors.field_reader(fields, self.sensor_values)

    def truth_values(self) -> tuple:
        """The :class:`PlantTruth` values as a plain tuple in :data:`TRUTH_FIELDS` order (cheap:
        for 1 ms trace rows; :meth:`truth` builds the dataclass)."""
        w = self._w
        s1, s2 = self._syn
        ww = self._ww
        j = self._j
        th = self._th
        heat = self._heat
        return (
            self._t, w[0], w[0], w[1], w[2], w[3], ww, ww * self._rw, self._accel,
            self._engine.torque_nm, self._motor.torque_nm, self._tm_limit,
            self._tc[0], self._tc[1], self._cap[0], self._cap[1],
            self._clutch[0].position_mm, self._clutch[1].position_mm,
            self._locked[0], self._locked[1], w[0] - w[1], w[0] - w[2],
            self._t_o, th, heat[0] + heat[1], heat[0], heat[1],
            self._temp[0], self._temp[1], self._transitions[0], self._transitions[1],
            s1.gear if s1.state in _REPORTED else 0,
            s2.gear if s2.state in _REPORTED else 0,
            s1.state, s2.state, s1.refused, s2.refused, self._t_load,
            self._work_in,
            0.5 * (j[0] * w[0] * w[0] + j[1] * w[1] * w[1] + j[2] * w[2] * w[2] + j[3] * w[3] * w[3]
                   + self._jv * ww * ww),
            0.5 * self._k * th * th, self._damp, self._road, self._sync_heat,
        )

    def truth_frame_values(self) -> tuple[float, float, float, float]:
        """``(output_torque_nm, slip2_rad_s, vehicle_accel_m_s2, clutch_energy_j)`` of :meth:`truth`
        (what the PLANT_Truth frame carries), without building the snapshot."""
        w = self._w
        heat = self._heat
        return self._t_o, w[0] - w[2], self._accel, heat[0] + heat[1]

    def trace_values(self) -> tuple:
        """The :data:`TRACE_TRUTH_FIELDS` of :meth:`truth_values`, in that order (cheaper still:
        what a 1 ms trace row needs, without the energy balance terms)."""
        w = self._w
        s1, s2 = self._syn
        heat = self._heat
        return (
            self._t, w[0], w[1], w[2], self._ww, self._ww * self._rw, self._accel,
            self._engine.torque_nm, self._motor.torque_nm, self._tc[0], self._tc[1],
            self._clutch[0].position_mm, self._clutch[1].position_mm,
            self._locked[0], self._locked[1], w[0] - w[1], w[0] - w[2], self._t_o,
            heat[0] + heat[1], self._temp[0], self._temp[1],
            s1.gear if s1.state in _REPORTED else 0,
            s2.gear if s2.state in _REPORTED else 0,
        )

    def truth(self) -> PlantTruth:
        """True plant state after the last step (SI units); cached until the next step."""
        obj = self._truth
        if obj is None:
            obj = object.__new__(PlantTruth)
            obj.__dict__.update(zip(TRUTH_FIELDS, self.truth_values()))  # fast frozen-dataclass build
            self._truth = obj
        return obj

    # --- fault hooks --------------------------------------------------------------------------
    def set_sensor_fault(self, name: str, kind: str = "stuck", value: float | None = None) -> None:
        """``stuck`` (at ``value``, or at the current reading if ``None``) or ``offset`` (+value)."""
        self._sensors.set_fault(name, kind, value)

    def clear_sensor_fault(self, name: str) -> None:
        self._sensors.clear_fault(name)

    def set_friction_scale(self, clutch: int, scale: float) -> None:
        """Scale the true μ of clutch 1 or 2 (step change of the friction coefficient)."""
        if clutch not in (1, 2):
            raise ValueError(f"clutch must be 1 or 2, got {clutch}")
        if not scale >= 0.0:
            raise ValueError(f"friction scale must be ≥ 0, got {scale}")
        self._friction_scale[clutch - 1] = float(scale)

    def set_actuator_fault(self, clutch: int, stuck_at_mm: float | None) -> None:
        """Stick clutch actuator 1 or 2 at ``stuck_at_mm`` (fault flag set); ``None`` clears."""
        if clutch not in (1, 2):
            raise ValueError(f"clutch must be 1 or 2, got {clutch}")
        act = self._clutch[clutch - 1]
        act.stuck_at_mm = None if stuck_at_mm is None else min(max(float(stuck_at_mm), 0.0), act.stroke_mm)
        self._truth = None

    def set_actuator_jam(self, clutch: int, jammed: bool) -> None:
        """Jam clutch actuator 1 or 2 where it is (rate limit 0, *no* fault flag: a silent stuck
        actuator); ``False`` restores the nominal rate."""
        if clutch not in (1, 2):
            raise ValueError(f"clutch must be 1 or 2, got {clutch}")
        self._clutch[clutch - 1].set_rate(0.0 if jammed else self.params.clutch_actuator_rate_mm_s)

    @property
    def time_s(self) -> float:
        return self._t
