//! ECU calibrations as TOML: [`VdcParams`] and [`AbsParams`], with located errors.
//!
//! Files speak degrees, bar and km/h (named so in the keys); the `*_si` accessors and
//! the ECUs work in SI.

use serde::Deserialize;

use crate::error::{Check, ParamError, located, non_negative, parse_toml, positive, read_file};
use crate::vehicle::GRAVITY;

/// The default VDC calibration, embedded.
pub const DEFAULT_VDC_TOML: &str = include_str!("../../data/ecu/vdc.toml");
/// The default ABS calibration, embedded.
pub const DEFAULT_ABS_TOML: &str = include_str!("../../data/ecu/abs.toml");

/// Pascal per bar.
pub const PA_PER_BAR: f64 = 1e5;

/// A VDC calibration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdcParams {
    /// Human-readable name.
    pub name: String,
    /// When false the VDC reports Off and never brakes.
    pub enabled: bool,
    /// Control cycle [s].
    pub cycle_s: f64,
    /// Standby below this speed [km/h].
    pub min_speed_kmh: f64,
    /// The ECU's model of the car.
    pub vehicle: VdcVehicle,
    /// Controller gains and bands.
    pub control: VdcControl,
    /// Brake distribution and limits.
    pub brakes: VdcBrakes,
    /// Input diagnostics and fallback.
    pub diagnostics: VdcDiagnostics,
}

/// The VDC's model of the car.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdcVehicle {
    /// Wheelbase [m].
    pub wheelbase_m: f64,
    /// Steering-wheel angle / road-wheel angle.
    pub steering_ratio: f64,
    /// Rolling radius [m].
    pub wheel_radius_m: f64,
    /// Understeer gradient [deg road-wheel angle per g].
    pub understeer_gradient_deg_per_g: f64,
    /// Road friction of the reference's bound.
    pub friction_coefficient: f64,
}

/// Controller gains and bands.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdcControl {
    /// [N m per deg/s].
    pub yaw_rate_gain_nm_per_deg_s: f64,
    /// [N m per deg/s^2].
    pub yaw_rate_damping_nm_per_deg_s2: f64,
    /// [deg/s].
    pub oversteer_deadband_deg_s: f64,
    /// [deg/s].
    pub understeer_deadband_deg_s: f64,
    /// [s].
    pub sideslip_leak_s: f64,
    /// [deg].
    pub sideslip_threshold_deg: f64,
    /// [N m per deg].
    pub sideslip_gain_nm_per_deg: f64,
    /// [N m per deg/s].
    pub sideslip_rate_gain_nm_per_deg_s: f64,
}

/// Brake distribution and limits.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdcBrakes {
    /// [N m per bar].
    pub front_yaw_moment_nm_per_bar: f64,
    /// [N m per bar].
    pub rear_yaw_moment_nm_per_bar: f64,
    /// [bar].
    pub max_front_bar: f64,
    /// [bar].
    pub max_rear_bar: f64,
    /// [bar/s].
    pub rise_bar_per_s: f64,
    /// [bar/s].
    pub fall_bar_per_s: f64,
}

/// What the VDC does once an input is missing beyond its threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// Run a strategy that does without the missing signal.
    Degrade,
    /// Release the brakes and report the fault.
    Disable,
}

/// Input diagnostics.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VdcDiagnostics {
    /// Strategy once a signal is declared missing.
    pub fallback: Fallback,
    /// [s] a signal must be back before the normal strategy returns.
    pub recovery_s: f64,
    /// Steering-wheel angle (range in deg).
    pub steer: SignalDiagnostic,
    /// Yaw rate (range in deg/s).
    pub yaw_rate: SignalDiagnostic,
    /// Lateral acceleration (range in m/s^2).
    pub lateral_acceleration: SignalDiagnostic,
    /// Wheel speeds (range in km/h).
    pub wheel_speeds: SignalDiagnostic,
}

/// One signal's diagnostic.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalDiagnostic {
    /// How long the signal may be missing or implausible before the fallback [s].
    pub intervention_threshold_s: f64,
    /// Values beyond this magnitude are implausible (signal's edge unit).
    pub max_abs: f64,
}

/// An ABS calibration file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AbsParams {
    /// Human-readable name.
    pub name: String,
    /// When false the brakes pass through unmodulated.
    pub enabled: bool,
    /// Control cycle [s].
    pub cycle_s: f64,
    /// Rolling radius [m].
    pub wheel_radius_m: f64,
    /// [km/h].
    pub min_speed_kmh: f64,
    /// Slip ratio that starts a pressure reduction.
    pub reduce_slip: f64,
    /// Slip ratio below which pressure may rise.
    pub increase_slip: f64,
    /// [bar/s].
    pub reduce_bar_per_s: f64,
    /// [bar/s].
    pub increase_bar_per_s: f64,
    /// [g].
    pub max_reference_deceleration_g: f64,
}

/// Longest time a calibration may give [s] (11.6 days, longer than any run): the
/// ECUs turn these into `Duration`s, which cannot hold much beyond 1.8e19 s.
const MAX_TIME_S: f64 = 1e6;

/// A time [s] in `0..=MAX_TIME_S`.
fn time_s(key: &'static str, v: f64) -> Check {
    non_negative(key, v)?;
    if v > MAX_TIME_S {
        return Err((key, format!("must be at most {MAX_TIME_S} s, got {v}")));
    }
    Ok(())
}

impl Default for VdcParams {
    fn default() -> Self {
        Self::from_toml_str(DEFAULT_VDC_TOML, "<embedded vdc.toml>")
            .expect("the embedded VDC calibration is valid")
    }
}

impl VdcParams {
    /// Parses and checks a calibration; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ParamError> {
        let p: Self = parse_toml(text, file)?;
        p.check().map_err(|e| located(text, file, e))?;
        Ok(p)
    }

    /// Reads a calibration file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let (text, file) = read_file(path)?;
        Self::from_toml_str(&text, &file)
    }

    fn check(&self) -> Check {
        positive("cycle_s", self.cycle_s)?;
        if self.cycle_s > 0.1 {
            return Err((
                "cycle_s",
                format!("must be at most 0.1 s, got {}", self.cycle_s),
            ));
        }
        non_negative("min_speed_kmh", self.min_speed_kmh)?;
        let v = &self.vehicle;
        positive("vehicle.wheelbase_m", v.wheelbase_m)?;
        positive("vehicle.steering_ratio", v.steering_ratio)?;
        positive("vehicle.wheel_radius_m", v.wheel_radius_m)?;
        if !v.understeer_gradient_deg_per_g.is_finite() {
            return Err((
                "vehicle.understeer_gradient_deg_per_g",
                "must be finite".into(),
            ));
        }
        positive("vehicle.friction_coefficient", v.friction_coefficient)?;
        let c = &self.control;
        non_negative(
            "control.yaw_rate_gain_nm_per_deg_s",
            c.yaw_rate_gain_nm_per_deg_s,
        )?;
        non_negative(
            "control.yaw_rate_damping_nm_per_deg_s2",
            c.yaw_rate_damping_nm_per_deg_s2,
        )?;
        non_negative(
            "control.oversteer_deadband_deg_s",
            c.oversteer_deadband_deg_s,
        )?;
        non_negative(
            "control.understeer_deadband_deg_s",
            c.understeer_deadband_deg_s,
        )?;
        positive("control.sideslip_leak_s", c.sideslip_leak_s)?;
        non_negative("control.sideslip_threshold_deg", c.sideslip_threshold_deg)?;
        non_negative(
            "control.sideslip_gain_nm_per_deg",
            c.sideslip_gain_nm_per_deg,
        )?;
        non_negative(
            "control.sideslip_rate_gain_nm_per_deg_s",
            c.sideslip_rate_gain_nm_per_deg_s,
        )?;
        let b = &self.brakes;
        positive(
            "brakes.front_yaw_moment_nm_per_bar",
            b.front_yaw_moment_nm_per_bar,
        )?;
        positive(
            "brakes.rear_yaw_moment_nm_per_bar",
            b.rear_yaw_moment_nm_per_bar,
        )?;
        for (key, v) in [
            ("brakes.max_front_bar", b.max_front_bar),
            ("brakes.max_rear_bar", b.max_rear_bar),
        ] {
            non_negative(key, v)?;
            // VDC_BrakeRequest carries 0..250 bar.
            if v > 250.0 {
                return Err((
                    key,
                    format!("must be at most 250 bar (the DBC range), got {v}"),
                ));
            }
        }
        positive("brakes.rise_bar_per_s", b.rise_bar_per_s)?;
        positive("brakes.fall_bar_per_s", b.fall_bar_per_s)?;
        let d = &self.diagnostics;
        time_s("diagnostics.recovery_s", d.recovery_s)?;
        for (t_key, r_key, s) in [
            (
                "diagnostics.steer.intervention_threshold_s",
                "diagnostics.steer.max_abs",
                &d.steer,
            ),
            (
                "diagnostics.yaw_rate.intervention_threshold_s",
                "diagnostics.yaw_rate.max_abs",
                &d.yaw_rate,
            ),
            (
                "diagnostics.lateral_acceleration.intervention_threshold_s",
                "diagnostics.lateral_acceleration.max_abs",
                &d.lateral_acceleration,
            ),
            (
                "diagnostics.wheel_speeds.intervention_threshold_s",
                "diagnostics.wheel_speeds.max_abs",
                &d.wheel_speeds,
            ),
        ] {
            time_s(t_key, s.intervention_threshold_s)?;
            positive(r_key, s.max_abs)?;
        }
        Ok(())
    }

    /// Understeer gradient [rad road-wheel angle per m/s^2].
    pub fn understeer_gradient_si(&self) -> f64 {
        self.vehicle.understeer_gradient_deg_per_g.to_radians() / GRAVITY
    }
}

impl Default for AbsParams {
    fn default() -> Self {
        Self::from_toml_str(DEFAULT_ABS_TOML, "<embedded abs.toml>")
            .expect("the embedded ABS calibration is valid")
    }
}

impl AbsParams {
    /// Parses and checks a calibration; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ParamError> {
        let p: Self = parse_toml(text, file)?;
        p.check().map_err(|e| located(text, file, e))?;
        Ok(p)
    }

    /// Reads a calibration file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let (text, file) = read_file(path)?;
        Self::from_toml_str(&text, &file)
    }

    fn check(&self) -> Check {
        positive("cycle_s", self.cycle_s)?;
        positive("wheel_radius_m", self.wheel_radius_m)?;
        non_negative("min_speed_kmh", self.min_speed_kmh)?;
        positive("reduce_slip", self.reduce_slip)?;
        positive("increase_slip", self.increase_slip)?;
        if self.increase_slip > self.reduce_slip || self.reduce_slip >= 1.0 {
            return Err((
                "increase_slip",
                format!(
                    "must satisfy increase_slip <= reduce_slip < 1, got {} and {}",
                    self.increase_slip, self.reduce_slip
                ),
            ));
        }
        positive("reduce_bar_per_s", self.reduce_bar_per_s)?;
        positive("increase_bar_per_s", self.increase_bar_per_s)?;
        positive(
            "max_reference_deceleration_g",
            self.max_reference_deceleration_g,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_calibrations_load() {
        let v = VdcParams::default();
        assert_eq!(v.cycle_s, 0.01);
        assert_eq!(v.diagnostics.fallback, Fallback::Degrade);
        let a = AbsParams::default();
        assert!(a.increase_slip < a.reduce_slip);
    }

    #[test]
    fn unknown_key_is_located() {
        let text = DEFAULT_VDC_TOML.replace("[control]", "[control]\nwobble = 1.0");
        let err = VdcParams::from_toml_str(&text, "vdc.toml")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("vdc.toml:"), "{err}");
        assert!(err.contains("wobble"), "{err}");
    }

    #[test]
    fn times_beyond_a_duration_are_refused_not_a_panic_later() {
        // Found by rt-plant/tests/fuzz_inputs.rs: `recovery_s = 1e308` loaded, then
        // `Vdc::new` panicked in `Duration::from_secs_f64`.
        for (from, to) in [
            ("recovery_s = 0.05", "recovery_s = 1e308"),
            (
                "intervention_threshold_s = 0.05",
                "intervention_threshold_s = 1e20",
            ),
        ] {
            assert!(DEFAULT_VDC_TOML.contains(from), "{from}");
            let text = DEFAULT_VDC_TOML.replacen(from, to, 1);
            let err = VdcParams::from_toml_str(&text, "vdc.toml")
                .unwrap_err()
                .to_string();
            let line = text.lines().position(|l| l.starts_with(to)).unwrap() + 1;
            assert!(err.starts_with(&format!("vdc.toml:{line}:")), "{err}");
            assert!(err.contains("at most 1000000 s"), "{err}");
        }
        let text = DEFAULT_VDC_TOML.replacen("recovery_s = 0.05", "recovery_s = 1e6", 1);
        let p = VdcParams::from_toml_str(&text, "vdc.toml").unwrap();
        crate::ecu::Vdc::new(p);
    }

    #[test]
    fn non_physical_value_names_key_and_line() {
        let text = DEFAULT_VDC_TOML.replace("max_front_bar = 120.0", "max_front_bar = 400.0");
        let err = VdcParams::from_toml_str(&text, "vdc.toml")
            .unwrap_err()
            .to_string();
        let line = text
            .lines()
            .position(|l| l.starts_with("max_front_bar"))
            .unwrap()
            + 1;
        assert!(err.starts_with(&format!("vdc.toml:{line}:")), "{err}");
        assert!(
            err.contains("brakes.max_front_bar") && err.contains("250"),
            "{err}"
        );
        let text = DEFAULT_ABS_TOML.replace("increase_slip = 0.08", "increase_slip = 0.3");
        let err = AbsParams::from_toml_str(&text, "abs.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("increase_slip"), "{err}");
        let text = DEFAULT_VDC_TOML.replace("fallback = \"degrade\"", "fallback = \"pray\"");
        let err = VdcParams::from_toml_str(&text, "vdc.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("pray") || err.contains("variant"), "{err}");
    }
}
