"""Typed parameter objects: the rig, the positioner under test and the torque controllers.

Defaults are physics.md sec. 9. Fields carry their unit in the name; everything is converted
to SI once, when a simulation record is built (:mod:`valverig.physics.record`). The objects are
pydantic models so that a rig or device record can store and validate them as JSON.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Strategy = Literal["pressure_limitation", "flow_control"]
STRATEGIES: tuple[str, ...] = ("pressure_limitation", "flow_control")


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class RigParameters(_Params):
    """The rig: transmission geometry (Table II), cylinder (Table III), hydraulics and sensors."""

    # eq. (1) geometry, Table II
    crank_radius_m: float = Field(0.260, gt=0.05, le=2.0, description="R, crank radius")
    pivot_x_m: float = Field(0.379, gt=0.0, le=5.0, description="xp, fixed pivot x")
    pivot_y_m: float = Field(0.147, ge=-5.0, le=5.0, description="yc, fixed pivot y")
    # cylinder, Table III
    bore_mm: float = Field(63.0, gt=5.0, le=500.0)
    rod_mm: float = Field(45.0, gt=1.0, le=400.0)
    stroke_m: float = Field(0.42, gt=0.01, le=5.0, description="S, piston stroke")
    l0_m: float = Field(0.171, gt=0.0, le=5.0, description="pin distance at zero extension")
    dead_volume_l: float = Field(0.15, gt=0.0, le=50.0, description="per chamber")
    pressure_limit_bar: float = Field(250.0, gt=10.0, le=700.0, description="P_max, safety relief")
    # oil
    bulk_modulus_pa: float = Field(1.5e9, gt=1e8, le=5e9)
    cylinder_leakage_m3_s_pa: float = Field(1e-13, ge=0.0, le=1e-10, description="C_i")
    # strategy B node (sec. 4)
    node_volume_l: float = Field(0.20, gt=0.0, le=50.0)
    pump_flow_l_min: float = Field(12.0, gt=0.0, le=500.0)
    relief_gain_m3_s_pa: float = Field(2.5e-10, gt=0.0, le=1e-7, description="k of eq. (5)")
    relief_natural_freq_hz: float = Field(12.0, gt=0.5, le=500.0)
    relief_damping: float = Field(0.7965, gt=0.05, le=3.0)
    relief_max_flow_l_min: float = Field(40.0, gt=0.0, le=1000.0)
    accumulator_volume_l: float = Field(1.5, gt=0.0, le=100.0, description="V0, gas at precharge")
    accumulator_precharge_bar_abs: float = Field(9.87, gt=1.0, le=300.0)
    accumulator_kappa: float = Field(1.4, ge=1.0, le=1.67)
    adjustable_compliance: bool = Field(
        True, description="scale precharge and relief gain with the profile's torque class (4.6)"
    )
    nominal_torque_nm: float = Field(5000.0, gt=0.0, description="torque class the node is set for")
    distributor_flow_l_min: float = Field(40.0, gt=0.0, description="K_d: flow per edge at 2 bar")
    distributor_transit_s: float = Field(0.05, ge=0.0, le=1.0)
    # strategy A supply and valve (sec. 3)
    supply_set_bar: float = Field(210.0, gt=10.0, le=700.0, description="P_set of A's supply")
    supply_volume_l: float = Field(0.30, gt=0.0, le=50.0)
    supply_accumulator_volume_l: float = Field(1.5, ge=0.0, le=100.0)
    supply_accumulator_precharge_bar_abs: float = Field(150.0, gt=1.0, le=600.0)
    port_compliance_m3_pa: float = Field(2e-11, ge=0.0, le=1e-8, description="c_port per port")
    valve_nominal_flow_l_min: float = Field(12.0, gt=0.0, description="annulus edge Q_N")
    valve_nominal_drop_bar: float = Field(35.0, gt=0.0)
    valve_natural_freq_hz: float = Field(100.0, gt=1.0, le=1000.0)
    valve_damping: float = Field(0.7, gt=0.05, le=3.0)
    valve_null_leakage_m3_s_pa: float = Field(2e-13, ge=0.0)
    # mechanics (sec. 7, 8)
    shaft_inertia_kg_m2: float = Field(0.40, gt=0.0, description="J_r0")
    piston_mass_kg: float = Field(10.0, gt=0.0)
    cylinder_inertia_kg_m2: float = Field(1.0, ge=0.0, description="J_cyl about its trunnion")
    joint_stiffness_n_m: float | None = Field(1e8, gt=0.0, description="k_j; null = rigid")
    joint_damping_n_s_m: float = Field(3e3, ge=0.0)
    joint_friction_static: float = Field(0.3, ge=0.0, le=2.0)
    joint_friction_kinetic: float = Field(0.15, ge=0.0, le=2.0)
    joint_radius_m: float = Field(0.010, gt=0.0, le=0.2)
    seal_friction_kinetic_n: float = Field(250.0, ge=0.0)
    seal_friction_static_n: float = Field(400.0, ge=0.0)
    seal_viscous_n_s_m: float = Field(1000.0, ge=0.0)
    # sensors
    torque_filter_hz: float = Field(17.5, gt=1.0, le=200.0)
    torque_noise_nm: float = Field(2.0, ge=0.0)
    encoder_counts: int = Field(65536, ge=256)

    @model_validator(mode="after")
    def _check(self) -> RigParameters:
        if self.rod_mm >= self.bore_mm:
            raise ValueError("rod_mm must be smaller than bore_mm")
        if self.joint_friction_kinetic > self.joint_friction_static:
            raise ValueError("joint_friction_kinetic must not exceed joint_friction_static")
        return self

    @property
    def cap_area_m2(self) -> float:
        return math.pi / 4 * (self.bore_mm * 1e-3) ** 2

    @property
    def annulus_area_m2(self) -> float:
        return math.pi / 4 * ((self.bore_mm * 1e-3) ** 2 - (self.rod_mm * 1e-3) ** 2)


class PositionerParameters(_Params):
    """The device under test in simulation: pneumatic single-acting scotch-yoke actuator with a
    preloaded return spring and its PI positioner (physics.md sec. 6; defaults sec. 9)."""

    yoke_arm_m: float = Field(0.12, gt=0.005, le=2.0, description="a, guide distance")
    piston_bore_m: float = Field(0.40, gt=0.01, le=3.0)
    dead_volume_l: float = Field(2.0, gt=0.0, le=500.0)
    polytropic_n: float = Field(1.2, ge=1.0, le=1.4)
    supply_temperature_k: float = Field(293.0, gt=200.0, le=400.0)
    supply_pressure_bar: float = Field(6.0, gt=0.5, le=20.0, description="gauge")
    spring_preload_n: float = Field(35000.0, ge=0.0)
    spring_rate_n_m: float = Field(60000.0, ge=0.0)
    valve_conductance_m3_s_pa: float = Field(1.8e-7, gt=0.0, le=1e-4, description="C_max, ISO 6358")
    critical_pressure_ratio: float = Field(0.3, gt=0.0, lt=1.0, description="b, ISO 6358")
    valve_time_constant_s: float = Field(0.020, gt=0.0, le=2.0)
    kp_per_rad: float = Field(20.0, ge=0.0, le=1e4)
    ki_per_rad_s: float = Field(10.0, ge=0.0, le=1e4)
    dead_band_pct: float = Field(
        0.0, ge=0.0, le=10.0,
        description="positioner dead band, % of span: the total width (ISA-75.25.01) of the "
                    "error band, ±dead_band_pct/2, in which the PI sees no error")
    setpoint_lag_s: float = Field(
        0.0, ge=0.0, le=60.0,
        description="time constant of the positioner's first-order setpoint filter (0: none)")
    rate_hz: float = Field(1000.0, ge=100.0, le=10000.0)
    shaft_inertia_kg_m2: float = Field(0.60, gt=0.0, description="J_p0")
    piston_mass_kg: float = Field(35.0, gt=0.0)
    coupling_stiffness_nm_rad: float | None = Field(1e6, gt=0.0, description="k_c; null = rigid")
    coupling_damping_nm_s_rad: float = Field(50.0, ge=0.0)
    joint_friction_static: float = Field(0.3, ge=0.0, le=2.0)
    joint_friction_kinetic: float = Field(0.15, ge=0.0, le=2.0)
    joint_radius_m: float = Field(0.010, gt=0.0, le=0.2)
    roller_radius_m: float = Field(0.030, gt=0.0, le=0.5)
    seal_friction_kinetic_n: float = Field(1500.0, ge=0.0)
    seal_friction_static_n: float = Field(2500.0, ge=0.0)
    travel_stop_margin_deg: float = Field(2.0, ge=0.0, le=20.0)

    @model_validator(mode="after")
    def _check(self) -> PositionerParameters:
        if self.joint_friction_kinetic > self.joint_friction_static:
            raise ValueError("joint_friction_kinetic must not exceed joint_friction_static")
        if self.seal_friction_kinetic_n > self.seal_friction_static_n:
            raise ValueError("seal_friction_kinetic_n must not exceed seal_friction_static_n")
        return self

    def scaled(self, s_m: float) -> PositionerParameters:
        """The actuator scaled to another torque class (physics.md sec. 8.6): A_pn, V_d,pn, F_s0,
        k_s, F_f,pn and C_max x s_M, so K_pos scales with s_M."""
        if not (s_m > 0 and math.isfinite(s_m)):
            raise ValueError("s_m must be a positive finite factor")
        return self.model_copy(
            update={
                "piston_bore_m": self.piston_bore_m * math.sqrt(s_m),
                "dead_volume_l": self.dead_volume_l * s_m,
                "spring_preload_n": self.spring_preload_n * s_m,
                "spring_rate_n_m": self.spring_rate_n_m * s_m,
                "seal_friction_kinetic_n": self.seal_friction_kinetic_n * s_m,
                "seal_friction_static_n": self.seal_friction_static_n * s_m,
                "valve_conductance_m3_s_pa": self.valve_conductance_m3_s_pa * s_m,
            }
        )


class ControllerSettings(_Params):
    """Torque-controller settings (sec. 3.2, 4.1); a job's controller overrides replace these."""

    rate_hz: float = Field(500.0, ge=100.0, le=1000.0)
    # strategy A
    flow_crossover_hz: float = Field(3.0, gt=0.1, le=50.0, description="ωc of A's force loop")
    flow_reversal_delay_s: float = Field(0.3, ge=0.0, le=5.0)
    flow_reversal_ramp_s: float = Field(1.0, gt=0.0, le=10.0)
    flow_min_edge_drop_bar: float = Field(5.0, gt=0.0)
    # strategy B
    pressure_bandwidth_hz: float = Field(1.5, gt=0.05, le=20.0, description="ω_B")
    pressure_kp_max: float = Field(20.0, gt=0.0, le=1000.0)
    pressure_correction_max_bar: float = Field(20.0, ge=0.0, le=200.0, description="Psl_max")
    reversal_hold_s: float = Field(0.3, ge=0.0, le=5.0, description="R0")
    reversal_ramp_s: float = Field(0.5, gt=0.0, le=5.0, description="R1")
    reversal_tolerance_bar: float = Field(1.0, gt=0.0, le=20.0)
    velocity_filter_hz: float = Field(50.0, gt=1.0, le=500.0)


def default_rig() -> RigParameters:
    return RigParameters()


def default_positioner() -> PositionerParameters:
    return PositionerParameters()
