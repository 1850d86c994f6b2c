//! Vehicle parameters: the TOML schema, loading with located errors, and checks that
//! every value is physical.
//!
//! The default vehicle (`data/bmw_320i.toml`, embedded) is the BMW 320i of the
//! CommonRoad vehicle-models parameter set 2, so runs compare with that public reference.

use serde::Deserialize;

use crate::error::{
    Check, ParamError, finite, located, non_negative, parse_toml, positive, read_file,
};

/// The default vehicle file, embedded so the bench runs with no files around.
pub const DEFAULT_VEHICLE_TOML: &str = include_str!("../data/bmw_320i.toml");

/// All parameters of one vehicle, in SI units.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Human-readable name.
    pub name: String,
    /// Masses and inertias.
    pub mass: MassParams,
    /// Geometry.
    pub geometry: GeometryParams,
    /// Springs, dampers and anti-roll bars.
    pub suspension: SuspensionParams,
    /// Steering ratio and limits.
    pub steering: SteeringParams,
    /// Wheel inertia, brakes and rolling resistance.
    pub wheels: WheelParams,
    /// Engine torque to the driven axle.
    pub powertrain: PowertrainParams,
    /// Aerodynamic drag.
    pub aero: AeroParams,
    /// Magic Formula tyre.
    pub tyre: TyreParams,
}

/// Masses and inertias.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    /// Sprung mass [kg].
    pub sprung_kg: f64,
    /// Unsprung mass of the front axle, both corners [kg].
    pub unsprung_front_axle_kg: f64,
    /// Unsprung mass of the rear axle, both corners [kg].
    pub unsprung_rear_axle_kg: f64,
    /// Roll inertia of the sprung mass about its centre of gravity [kg m^2].
    pub roll_inertia_kgm2: f64,
    /// Pitch inertia of the sprung mass about its centre of gravity [kg m^2].
    pub pitch_inertia_kgm2: f64,
    /// Yaw inertia of the whole vehicle [kg m^2].
    pub yaw_inertia_kgm2: f64,
}

/// Geometry.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryParams {
    /// Sprung-mass centre of gravity to front axle [m].
    pub cg_to_front_axle_m: f64,
    /// Sprung-mass centre of gravity to rear axle [m].
    pub cg_to_rear_axle_m: f64,
    /// Front track width [m].
    pub track_front_m: f64,
    /// Rear track width [m].
    pub track_rear_m: f64,
    /// Height of the sprung-mass centre of gravity above the ground [m].
    pub sprung_cg_height_m: f64,
    /// Effective rolling radius [m]; also the unsprung centre-of-gravity height.
    pub wheel_radius_m: f64,
}

/// Suspension, per corner unless said otherwise.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuspensionParams {
    /// Front spring rate per corner [N/m].
    pub spring_front_n_per_m: f64,
    /// Front damping rate per corner [N s/m].
    pub damper_front_ns_per_m: f64,
    /// Rear spring rate per corner [N/m].
    pub spring_rear_n_per_m: f64,
    /// Rear damping rate per corner [N s/m].
    pub damper_rear_ns_per_m: f64,
    /// Front anti-roll bar stiffness, per axle [N m/rad].
    pub anti_roll_front_nm_per_rad: f64,
    /// Rear anti-roll bar stiffness, per axle [N m/rad].
    pub anti_roll_rear_nm_per_rad: f64,
    /// Front camber change per suspension extension [rad/m] (CommonRoad D_f): a wheel's
    /// inclination to the ground is the body roll plus this times its corner's
    /// extension, mirrored left/right, so in pure roll the front wheels lean
    /// `1 + D_f T_f / 2` times the body roll.
    pub camber_per_extension_front_rad_per_m: f64,
    /// Rear camber change per suspension extension [rad/m] (CommonRoad D_r).
    pub camber_per_extension_rear_rad_per_m: f64,
}

/// Steering.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteeringParams {
    /// Steering-wheel angle divided by front road-wheel angle.
    pub ratio: f64,
    /// Largest front road-wheel angle [rad]; larger commands are clipped.
    pub max_road_wheel_angle_rad: f64,
}

/// Wheels and brakes.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelParams {
    /// Spin inertia of one wheel [kg m^2].
    pub spin_inertia_kgm2: f64,
    /// Brake torque per brake pressure, each front wheel [N m/Pa].
    pub brake_gain_front_nm_per_pa: f64,
    /// Brake torque per brake pressure, each rear wheel [N m/Pa].
    pub brake_gain_rear_nm_per_pa: f64,
    /// Rolling-resistance coefficient (force / normal load).
    pub rolling_resistance: f64,
}

/// Which axle the engine drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DrivenAxle {
    /// Front-wheel drive.
    Front,
    /// Rear-wheel drive.
    Rear,
}

/// Powertrain: throttle 0..1 scales the available axle torque.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowertrainParams {
    /// The driven axle (torque split equally left and right: open differential).
    pub driven_axle: DrivenAxle,
    /// Largest torque at the driven axle [N m].
    pub max_axle_torque_nm: f64,
    /// Largest power at the driven axle [W].
    pub max_power_w: f64,
}

/// Aerodynamic drag.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AeroParams {
    /// Drag coefficient.
    pub drag_coefficient: f64,
    /// Frontal area [m^2].
    pub frontal_area_m2: f64,
    /// Air density [kg/m^3].
    pub air_density_kg_per_m3: f64,
    /// Height above the ground where drag acts [m] (pitches the body).
    pub centre_of_pressure_height_m: f64,
}

/// Magic Formula tyre coefficients (the Pacejka 2002 / MF 5.2 names, all scaling
/// factors 1) plus the transient (relaxation) parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // coefficient names are the Magic Formula's own
pub struct TyreParams {
    /// Longitudinal relaxation length [m].
    pub relaxation_length_longitudinal_m: f64,
    /// Lateral relaxation length [m].
    pub relaxation_length_lateral_m: f64,
    /// Speed floor of the slip relaxation rate [m/s], keeps slips defined at standstill.
    pub relaxation_min_speed_m_per_s: f64,
    /// Nominal load for the load-dependence terms p_dx2, p_dy2 [N].
    pub nominal_load_n: f64,
    pub p_cx1: f64,
    pub p_dx1: f64,
    pub p_dx2: f64,
    /// Camber dependence of the longitudinal friction, `mu (1 - p_dx3 gamma^2)`.
    pub p_dx3: f64,
    pub p_ex1: f64,
    pub p_kx1: f64,
    pub p_hx1: f64,
    pub p_vx1: f64,
    pub r_bx1: f64,
    pub r_bx2: f64,
    pub r_cx1: f64,
    pub r_ex1: f64,
    pub r_hx1: f64,
    pub p_cy1: f64,
    pub p_dy1: f64,
    pub p_dy2: f64,
    /// Camber dependence of the lateral friction, `mu (1 - p_dy3 gamma^2)`.
    pub p_dy3: f64,
    pub p_ey1: f64,
    pub p_ky1: f64,
    /// Horizontal shift of the lateral curve per camber [rad/rad].
    pub p_hy3: f64,
    /// Vertical shift of the lateral force per camber and load [1/rad].
    pub p_vy3: f64,
    pub r_by1: f64,
    pub r_by2: f64,
    pub r_by3: f64,
    pub r_cy1: f64,
    pub r_ey1: f64,
    pub r_hy1: f64,
    pub r_vy1: f64,
    /// Camber dependence of the slip-ratio-induced lateral force.
    pub r_vy3: f64,
    pub r_vy4: f64,
    pub r_vy5: f64,
    pub r_vy6: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self::from_toml_str(DEFAULT_VEHICLE_TOML, "<embedded bmw_320i.toml>")
            .expect("the embedded default vehicle file is valid")
    }
}

impl VehicleParams {
    /// Parses and checks a vehicle file; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ParamError> {
        let params: Self = parse_toml(text, file)?;
        params.check().map_err(|e| located(text, file, e))?;
        Ok(params)
    }

    /// Reads, parses and checks a vehicle file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let (text, file) = read_file(path)?;
        Self::from_toml_str(&text, &file)
    }

    /// The first non-physical value as (dotted key, reason).
    fn check(&self) -> Check {
        let m = &self.mass;
        positive("mass.sprung_kg", m.sprung_kg)?;
        non_negative("mass.unsprung_front_axle_kg", m.unsprung_front_axle_kg)?;
        non_negative("mass.unsprung_rear_axle_kg", m.unsprung_rear_axle_kg)?;
        positive("mass.roll_inertia_kgm2", m.roll_inertia_kgm2)?;
        positive("mass.pitch_inertia_kgm2", m.pitch_inertia_kgm2)?;
        positive("mass.yaw_inertia_kgm2", m.yaw_inertia_kgm2)?;
        let g = &self.geometry;
        positive("geometry.cg_to_front_axle_m", g.cg_to_front_axle_m)?;
        positive("geometry.cg_to_rear_axle_m", g.cg_to_rear_axle_m)?;
        positive("geometry.track_front_m", g.track_front_m)?;
        positive("geometry.track_rear_m", g.track_rear_m)?;
        positive("geometry.sprung_cg_height_m", g.sprung_cg_height_m)?;
        positive("geometry.wheel_radius_m", g.wheel_radius_m)?;
        let s = &self.suspension;
        positive("suspension.spring_front_n_per_m", s.spring_front_n_per_m)?;
        non_negative("suspension.damper_front_ns_per_m", s.damper_front_ns_per_m)?;
        positive("suspension.spring_rear_n_per_m", s.spring_rear_n_per_m)?;
        non_negative("suspension.damper_rear_ns_per_m", s.damper_rear_ns_per_m)?;
        non_negative(
            "suspension.anti_roll_front_nm_per_rad",
            s.anti_roll_front_nm_per_rad,
        )?;
        non_negative(
            "suspension.anti_roll_rear_nm_per_rad",
            s.anti_roll_rear_nm_per_rad,
        )?;
        finite(
            "suspension.camber_per_extension_front_rad_per_m",
            s.camber_per_extension_front_rad_per_m,
        )?;
        finite(
            "suspension.camber_per_extension_rear_rad_per_m",
            s.camber_per_extension_rear_rad_per_m,
        )?;
        positive("steering.ratio", self.steering.ratio)?;
        positive(
            "steering.max_road_wheel_angle_rad",
            self.steering.max_road_wheel_angle_rad,
        )?;
        let w = &self.wheels;
        positive("wheels.spin_inertia_kgm2", w.spin_inertia_kgm2)?;
        non_negative(
            "wheels.brake_gain_front_nm_per_pa",
            w.brake_gain_front_nm_per_pa,
        )?;
        non_negative(
            "wheels.brake_gain_rear_nm_per_pa",
            w.brake_gain_rear_nm_per_pa,
        )?;
        non_negative("wheels.rolling_resistance", w.rolling_resistance)?;
        non_negative(
            "powertrain.max_axle_torque_nm",
            self.powertrain.max_axle_torque_nm,
        )?;
        positive("powertrain.max_power_w", self.powertrain.max_power_w)?;
        let a = &self.aero;
        non_negative("aero.drag_coefficient", a.drag_coefficient)?;
        non_negative("aero.frontal_area_m2", a.frontal_area_m2)?;
        non_negative("aero.air_density_kg_per_m3", a.air_density_kg_per_m3)?;
        non_negative(
            "aero.centre_of_pressure_height_m",
            a.centre_of_pressure_height_m,
        )?;
        let t = &self.tyre;
        positive(
            "tyre.relaxation_length_longitudinal_m",
            t.relaxation_length_longitudinal_m,
        )?;
        positive(
            "tyre.relaxation_length_lateral_m",
            t.relaxation_length_lateral_m,
        )?;
        positive(
            "tyre.relaxation_min_speed_m_per_s",
            t.relaxation_min_speed_m_per_s,
        )?;
        positive("tyre.nominal_load_n", t.nominal_load_n)?;
        positive("tyre.p_cx1", t.p_cx1)?;
        positive("tyre.p_dx1", t.p_dx1)?;
        positive("tyre.p_kx1", t.p_kx1)?;
        positive("tyre.p_cy1", t.p_cy1)?;
        positive("tyre.p_dy1", t.p_dy1)?;
        // The lateral stiffness factor is negative in the CommonRoad sign convention
        // (force opposes the slip angle); a positive one would push the tyre sideways.
        if !(t.p_ky1.is_finite() && t.p_ky1 < 0.0) {
            return Err((
                "tyre.p_ky1",
                format!(
                    "must be a finite number < 0 (lateral force opposes slip), got {}",
                    t.p_ky1
                ),
            ));
        }
        for (key, v) in [
            ("tyre.p_dx2", t.p_dx2),
            ("tyre.p_dx3", t.p_dx3),
            ("tyre.p_dy3", t.p_dy3),
            ("tyre.p_hy3", t.p_hy3),
            ("tyre.p_vy3", t.p_vy3),
            ("tyre.r_vy3", t.r_vy3),
            ("tyre.p_ex1", t.p_ex1),
            ("tyre.p_hx1", t.p_hx1),
            ("tyre.p_vx1", t.p_vx1),
            ("tyre.r_bx1", t.r_bx1),
            ("tyre.r_bx2", t.r_bx2),
            ("tyre.r_cx1", t.r_cx1),
            ("tyre.r_ex1", t.r_ex1),
            ("tyre.r_hx1", t.r_hx1),
            ("tyre.p_dy2", t.p_dy2),
            ("tyre.p_ey1", t.p_ey1),
            ("tyre.r_by1", t.r_by1),
            ("tyre.r_by2", t.r_by2),
            ("tyre.r_by3", t.r_by3),
            ("tyre.r_cy1", t.r_cy1),
            ("tyre.r_ey1", t.r_ey1),
            ("tyre.r_hy1", t.r_hy1),
            ("tyre.r_vy1", t.r_vy1),
            ("tyre.r_vy4", t.r_vy4),
            ("tyre.r_vy5", t.r_vy5),
            ("tyre.r_vy6", t.r_vy6),
        ] {
            finite(key, v)?;
        }
        Ok(())
    }
}
