//! FMVSS 126 helpers for ECU validation: the 0.3 g reference angle "A", the amplitude
//! series of the standard, and the pass/fail reading of a sine-with-dwell run.
//!
//! Two readings differ from `metrics::fmvss126` on purpose:
//! - the reference angle fits only the slowly increasing steer's samples up to the
//!   first time the lateral acceleration reaches 0.375 g (S7.6: the linear range of
//!   the ramp). Samples from later in the ramp, when the car may be at its limit or
//!   spinning, pass through the 0.1 to 0.375 g band again and would bend the fit;
//! - the yaw-rate ratios are judged by magnitude (S5.2.1/S5.2.2: the yaw rate at
//!   1.00 s and 1.75 s after completion of steer "shall not exceed" 35 % and 20 % of
//!   the first peak), so a car that swings back through zero into a spin the other
//!   way fails; and the responsiveness criterion applies to amplitudes of 5 A and
//!   more only (S5.2.3).

use crate::maneuver::{Maneuver, SteerSpec};
use crate::metrics;
use crate::params::VehicleParams;
use crate::sim;
use crate::trace::Trace;
use crate::vehicle::Integrator;

/// The steering-wheel angle [rad] at which the slowly increasing steer (built-in
/// `fmvss126_sis`, 13.5 deg/s at 80 km/h) reaches 0.3 g, from a least-squares line
/// through its samples between 0.1 g and 0.375 g before it first reaches 0.375 g.
pub fn reference_angle(params: &VehicleParams) -> Option<f64> {
    let sis = Maneuver::built_in("fmvss126_sis")?;
    let trace = sim::simulate(params, &sis, Integrator::default());
    metrics::sis_reference_angle(&trace)
}

/// The standard's amplitude factors: 1.5 A, then steps of 0.5 A up to 6.5 A or
/// 270 deg, whichever is smaller (the 270 deg run included when 6.5 A exceeds it).
pub fn amplitude_series(reference_angle: f64) -> Vec<f64> {
    let a = reference_angle.to_degrees();
    let mut factors = Vec::new();
    let mut k = 3; // 1.5 A in half-A steps
    while k <= 13 && 0.5 * f64::from(k) * a <= 270.0 {
        factors.push(0.5 * f64::from(k));
        k += 1;
    }
    if k <= 13 {
        factors.push(270.0 / a);
    }
    factors
}

/// The built-in sine with dwell at `amplitude_deg` (positive: first steer left).
pub fn sine_with_dwell(amplitude_deg: f64) -> Maneuver {
    let mut m = Maneuver::built_in("fmvss126_sine_with_dwell").expect("built in");
    if let SteerSpec::SineWithDwell {
        amplitude_deg: a,
        amplitude_factor,
        ..
    } = &mut m.steer
    {
        *a = Some(amplitude_deg);
        *amplitude_factor = None;
    }
    m
}

/// The criteria of one sine-with-dwell run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwdResult {
    /// Steering amplitude [deg].
    pub amplitude_deg: f64,
    /// Amplitude / A.
    pub factor: f64,
    /// First peak yaw rate after the steering reverses [deg/s].
    pub first_peak_deg_s: f64,
    /// |yaw rate| 1.00 s after completion of steer / |first peak|.
    pub ratio_1_00: f64,
    /// |yaw rate| 1.75 s after completion of steer / |first peak|.
    pub ratio_1_75: f64,
    /// Lateral displacement 1.07 s after beginning of steer [m].
    pub displacement_m: f64,
}

impl SwdResult {
    /// Lateral stability: ratios at most 35 % and 20 %.
    pub fn stability_pass(&self) -> bool {
        self.ratio_1_00 <= 0.35 && self.ratio_1_75 <= 0.20
    }

    /// Responsiveness (vehicles up to 3500 kg): at least 1.83 m; only judged at
    /// amplitudes of 5 A and more (`None` below).
    pub fn responsiveness_pass(&self) -> Option<bool> {
        (self.factor >= 5.0 - 1e-9).then_some(self.displacement_m >= 1.83)
    }

    /// Both criteria that apply.
    pub fn pass(&self) -> bool {
        self.stability_pass() && self.responsiveness_pass().unwrap_or(true)
    }
}

/// Reads the criteria off a sine-with-dwell trace.
pub fn evaluate(trace: &Trace, maneuver: &Maneuver, reference_angle: f64) -> Option<SwdResult> {
    let SteerSpec::SineWithDwell {
        frequency_hz,
        amplitude_deg: Some(amplitude),
        ..
    } = maneuver.steer
    else {
        return None;
    };
    let (bos, cos) = maneuver.steer_window()?;
    let f = metrics::fmvss126(trace, bos, cos, frequency_hz, amplitude.signum())?;
    let peak = f.first_peak_yaw_rate;
    let r100 = metrics::value_at(trace, cos + 1.0, |s| s.out.sensors.yaw_rate)?;
    let r175 = metrics::value_at(trace, cos + 1.75, |s| s.out.sensors.yaw_rate)?;
    Some(SwdResult {
        amplitude_deg: amplitude.abs(),
        factor: amplitude.abs() / reference_angle.to_degrees(),
        first_peak_deg_s: peak.to_degrees(),
        ratio_1_00: (r100 / peak).abs(),
        ratio_1_75: (r175 / peak).abs(),
        displacement_m: f.lateral_displacement_1_07,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn amplitude_series_follows_the_standard() {
        let a = 20f64.to_radians();
        let s = amplitude_series(a);
        assert_eq!(s.first(), Some(&1.5));
        assert_eq!(s.last(), Some(&6.5));
        assert_eq!(s.len(), 11);
        // A = 50 deg: 6.5 A = 325 deg > 270, so the series stops at 5 A (250 deg)
        // and ends with the 270 deg run.
        let s = amplitude_series(50f64.to_radians());
        assert_eq!(s[s.len() - 2], 5.0);
        assert!((s[s.len() - 1] * 50.0 - 270.0).abs() < 1e-9);
    }
}
