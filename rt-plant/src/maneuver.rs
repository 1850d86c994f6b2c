//! Maneuvers as data: a TOML file gives the initial speed, the steering-wheel input
//! (a parametric shape, a time series, or a path for the path-following driver), the
//! speed-hold target and optional throttle and brake time series.
//!
//! Degrees and km/h appear only in the file (named so in the keys); everything is SI
//! once parsed.

use serde::Deserialize;

use crate::error::{Check, ParamError, finite, located, parse_toml, positive, read_file};

/// The maneuvers shipped with the crate, embedded: (name, TOML text). The first is the
/// default (the paper's ISO 7401 step steer).
pub const BUILT_IN: &[(&str, &str)] = &[
    (
        "iso7401_step",
        include_str!("../data/maneuvers/iso7401_step.toml"),
    ),
    (
        "iso7401_sine",
        include_str!("../data/maneuvers/iso7401_sine.toml"),
    ),
    (
        "iso7401_pulse",
        include_str!("../data/maneuvers/iso7401_pulse.toml"),
    ),
    (
        "fmvss126_sis",
        include_str!("../data/maneuvers/fmvss126_sis.toml"),
    ),
    (
        "fmvss126_sine_with_dwell",
        include_str!("../data/maneuvers/fmvss126_sine_with_dwell.toml"),
    ),
    (
        "iso4138_circle",
        include_str!("../data/maneuvers/iso4138_circle.toml"),
    ),
    (
        "iso3888_2_lane_change",
        include_str!("../data/maneuvers/iso3888_2_lane_change.toml"),
    ),
];

/// Most integration steps of a maneuver (`duration_s / step_s`): one hour at 1 ms.
pub const MAX_STEPS: u64 = 3_600_000;

/// Largest path coordinate and circle radius [m] (1000 km).
const MAX_COORDINATE_M: f64 = 1e6;
/// Longest preview time of the path-following driver [s].
const MAX_PREVIEW_S: f64 = 60.0;
/// Longest shortest-preview distance of the path-following driver [m].
const MAX_PREVIEW_M: f64 = 10_000.0;

/// A maneuver file, as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Maneuver {
    /// Human-readable name.
    pub name: String,
    /// Length of the run [s].
    pub duration_s: f64,
    /// Integration step [s]; 1 ms when absent.
    #[serde(default = "default_step")]
    pub step_s: f64,
    /// Speed at the start [km/h].
    pub initial_speed_kmh: f64,
    /// Speed-hold driver (PI on throttle); none = throttle from `throttle` or zero.
    pub speed: Option<SpeedHoldSpec>,
    /// The steering input.
    pub steer: SteerSpec,
    /// Throttle time series (overrides the speed hold while given).
    pub throttle: Option<Series1>,
    /// Brake-pressure time series, per wheel.
    pub brake: Option<BrakeSeries>,
}

fn default_step() -> f64 {
    0.001
}

/// Speed hold: the driver's throttle PI.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedHoldSpec {
    /// Target speed [km/h].
    pub target_kmh: f64,
    /// Target rises at this rate from `ramp_start_s` [km/h per s] (ISO 4138 runs).
    #[serde(default)]
    pub ramp_kmh_per_s: f64,
    /// When the target starts rising [s].
    #[serde(default)]
    pub ramp_start_s: f64,
    /// From this time on the driver lifts off (coasting, FMVSS 126) [s].
    pub release_at_s: Option<f64>,
    /// From this time on the throttle stays where the speed hold had it (ISO 7401:
    /// throttle kept constant during the response; the speed may fall) [s].
    pub hold_throttle_at_s: Option<f64>,
}

/// The steering-wheel input.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SteerSpec {
    /// Ramp from zero to `amplitude_deg` in `ramp_s` from `start_s`, then hold
    /// (ISO 7401 step input).
    Step {
        /// Start of the ramp [s].
        start_s: f64,
        /// Final steering-wheel angle [deg], positive left.
        amplitude_deg: f64,
        /// Ramp duration [s].
        ramp_s: f64,
    },
    /// Sine of `cycles` full periods from `start_s` (ISO 7401 sinusoidal input).
    Sine {
        /// Start [s].
        start_s: f64,
        /// Amplitude [deg].
        amplitude_deg: f64,
        /// Frequency [Hz].
        frequency_hz: f64,
        /// Number of full periods.
        cycles: f64,
    },
    /// Triangular pulse of base `width_s` from `start_s` (ISO 7401 pulse input).
    Pulse {
        /// Start [s].
        start_s: f64,
        /// Peak [deg].
        amplitude_deg: f64,
        /// Base width [s].
        width_s: f64,
    },
    /// Slowly increasing steer at a constant rate up to `max_deg` (FMVSS 126 SIS).
    Ramp {
        /// Start [s].
        start_s: f64,
        /// Rate [deg/s].
        rate_deg_per_s: f64,
        /// Held from when reached [deg].
        max_deg: f64,
    },
    /// FMVSS 126 sine with dwell: a sine at `frequency_hz` whose second peak is held
    /// for `dwell_s`, then the last quarter period back to zero.
    SineWithDwell {
        /// Beginning of steer [s].
        start_s: f64,
        /// Frequency [Hz] (0.7 in the standard).
        frequency_hz: f64,
        /// Dwell [s] (0.5 in the standard).
        dwell_s: f64,
        /// Amplitude [deg]; give this or `amplitude_factor`.
        amplitude_deg: Option<f64>,
        /// Amplitude as a multiple of the angle that gives 0.3 g in the slowly
        /// increasing steer at 80 km/h (computed by running that maneuver). Negative
        /// starts to the right.
        amplitude_factor: Option<f64>,
    },
    /// A time series of steering-wheel angle, linearly interpolated, held at the ends.
    Points {
        /// `[time_s, angle_deg]` pairs, time increasing.
        points: Vec<[f64; 2]>,
    },
    /// Closed loop: a pure-pursuit driver follows a polyline (ISO 3888-2 lane change).
    Path {
        /// `[x_m, y_m]` points in the earth frame (the car starts at the origin heading
        /// along +x).
        points: Vec<[f64; 2]>,
        /// Preview time [s]; the aim point is `max(preview_min_m, preview_s * speed)`
        /// ahead along the path.
        preview_s: f64,
        /// Shortest preview distance [m].
        preview_min_m: f64,
        /// Gates `[x_start_m, x_end_m, y_min_m, y_max_m]`: the band the centre of
        /// gravity must stay in over each stretch (a cone lane narrowed by half the
        /// car's width on each side), checked by [`crate::metrics::gates`].
        #[serde(default)]
        gates: Vec<[f64; 4]>,
    },
    /// Closed loop: follow a circle of `radius_m`, centre on the left of the start
    /// (ISO 4138 constant radius).
    Circle {
        /// Radius [m]; negative turns right.
        radius_m: f64,
        /// Preview time [s].
        preview_s: f64,
        /// Shortest preview distance [m].
        preview_min_m: f64,
    },
}

/// A scalar time series.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Series1 {
    /// `[time_s, value]`, linearly interpolated, held at the ends.
    pub points: Vec<[f64; 2]>,
}

/// Brake pressure per wheel.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrakeSeries {
    /// `[time_s, fl_pa, fr_pa, rl_pa, rr_pa]`, linearly interpolated.
    pub points: Vec<[f64; 5]>,
}

impl Maneuver {
    /// The default maneuver: ISO 7401 step steer, 100 deg in 0.25 s at 100 km/h.
    pub fn default_step_steer() -> Self {
        Self::built_in("iso7401_step").expect("the embedded step steer is valid")
    }

    /// A built-in maneuver by name (see [`BUILT_IN`]).
    pub fn built_in(name: &str) -> Option<Self> {
        let (_, text) = BUILT_IN.iter().find(|(n, _)| *n == name)?;
        Some(
            Self::from_toml_str(text, &format!("<embedded {name}.toml>"))
                .expect("embedded maneuvers are valid"),
        )
    }

    /// Parses and checks a maneuver; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ParamError> {
        let m: Self = parse_toml(text, file)?;
        m.check().map_err(|e| located(text, file, e))?;
        Ok(m)
    }

    /// Reads a maneuver file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let (text, file) = read_file(path)?;
        Self::from_toml_str(&text, &file)
    }

    fn check(&self) -> Check {
        // The aim point is `max(preview_min_m, preview_s * speed)` ahead: a preview
        // that overflows to infinity at driving speeds steers NaN.
        fn preview(preview_s: f64, preview_min_m: f64) -> Check {
            positive("steer.preview_s", preview_s)?;
            positive("steer.preview_min_m", preview_min_m)?;
            if preview_s > MAX_PREVIEW_S {
                return Err((
                    "steer.preview_s",
                    format!("must be at most {MAX_PREVIEW_S} s, got {preview_s}"),
                ));
            }
            if preview_min_m > MAX_PREVIEW_M {
                return Err((
                    "steer.preview_min_m",
                    format!("must be at most {MAX_PREVIEW_M} m, got {preview_min_m}"),
                ));
            }
            Ok(())
        }
        fn increasing<const N: usize>(key: &'static str, pts: &[[f64; N]]) -> Check {
            if pts.is_empty() {
                return Err((key, "needs at least one point".into()));
            }
            if pts.iter().flatten().any(|v| !v.is_finite()) {
                return Err((key, "holds a value that is not finite".into()));
            }
            if pts.windows(2).any(|w| w[1][0] <= w[0][0]) {
                return Err((key, "first column must increase strictly".into()));
            }
            Ok(())
        }
        positive("duration_s", self.duration_s)?;
        positive("step_s", self.step_s)?;
        if self.step_s > 0.01 {
            return Err((
                "step_s",
                format!("must be at most 0.01 s, got {}", self.step_s),
            ));
        }
        // A run keeps a trace sample per step in memory and sizes it up front.
        let steps = (self.duration_s / self.step_s).round();
        // Both are finite and positive (checked above): `steps` is a number or infinite.
        if steps > MAX_STEPS as f64 {
            return Err((
                "duration_s",
                format!(
                    "is {steps} steps of {} s; at most {MAX_STEPS} (an hour at 1 ms)",
                    self.step_s
                ),
            ));
        }
        if !(self.initial_speed_kmh.is_finite() && self.initial_speed_kmh >= 0.0) {
            return Err((
                "initial_speed_kmh",
                format!("must be >= 0, got {}", self.initial_speed_kmh),
            ));
        }
        if let Some(s) = &self.speed {
            if !(s.target_kmh.is_finite() && s.target_kmh >= 0.0) {
                return Err((
                    "speed.target_kmh",
                    format!("must be >= 0, got {}", s.target_kmh),
                ));
            }
            finite("speed.ramp_kmh_per_s", s.ramp_kmh_per_s)?;
            finite("speed.ramp_start_s", s.ramp_start_s)?;
            if let Some(r) = s.release_at_s {
                finite("speed.release_at_s", r)?;
            }
            if let Some(r) = s.hold_throttle_at_s {
                finite("speed.hold_throttle_at_s", r)?;
            }
        }
        match &self.steer {
            SteerSpec::Step {
                start_s,
                amplitude_deg,
                ramp_s,
            } => {
                finite("steer.start_s", *start_s)?;
                finite("steer.amplitude_deg", *amplitude_deg)?;
                positive("steer.ramp_s", *ramp_s)?;
            }
            SteerSpec::Sine {
                start_s,
                amplitude_deg,
                frequency_hz,
                cycles,
            } => {
                finite("steer.start_s", *start_s)?;
                finite("steer.amplitude_deg", *amplitude_deg)?;
                positive("steer.frequency_hz", *frequency_hz)?;
                positive("steer.cycles", *cycles)?;
            }
            SteerSpec::Pulse {
                start_s,
                amplitude_deg,
                width_s,
            } => {
                finite("steer.start_s", *start_s)?;
                finite("steer.amplitude_deg", *amplitude_deg)?;
                positive("steer.width_s", *width_s)?;
            }
            SteerSpec::Ramp {
                start_s,
                rate_deg_per_s,
                max_deg,
            } => {
                finite("steer.start_s", *start_s)?;
                finite("steer.rate_deg_per_s", *rate_deg_per_s)?;
                finite("steer.max_deg", *max_deg)?;
            }
            SteerSpec::SineWithDwell {
                start_s,
                frequency_hz,
                dwell_s,
                amplitude_deg,
                amplitude_factor,
            } => {
                finite("steer.start_s", *start_s)?;
                positive("steer.frequency_hz", *frequency_hz)?;
                if !(dwell_s.is_finite() && *dwell_s >= 0.0) {
                    return Err(("steer.dwell_s", format!("must be >= 0, got {dwell_s}")));
                }
                match (amplitude_deg, amplitude_factor) {
                    (Some(a), None) => finite("steer.amplitude_deg", *a)?,
                    (None, Some(f)) => finite("steer.amplitude_factor", *f)?,
                    _ => {
                        return Err((
                            "steer",
                            "give exactly one of amplitude_deg and amplitude_factor".into(),
                        ));
                    }
                }
            }
            SteerSpec::Points { points } => increasing("steer.points", points)?,
            SteerSpec::Path {
                points,
                preview_s,
                preview_min_m,
                gates,
            } => {
                if points.len() < 2 || points.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(("steer.points", "needs at least two finite points".into()));
                }
                // Arc lengths and aim points are sums and products of coordinates.
                if points.iter().flatten().any(|v| v.abs() > MAX_COORDINATE_M) {
                    return Err((
                        "steer.points",
                        format!("coordinates must be within +-{MAX_COORDINATE_M} m"),
                    ));
                }
                if gates
                    .iter()
                    .any(|g| g.iter().any(|v| !v.is_finite()) || g[1] <= g[0] || g[3] < g[2])
                {
                    return Err((
                        "steer.gates",
                        "each gate is [x_start, x_end, y_min, y_max] with x_end > x_start, y_max >= y_min".into(),
                    ));
                }
                preview(*preview_s, *preview_min_m)?;
            }
            SteerSpec::Circle {
                radius_m,
                preview_s,
                preview_min_m,
            } => {
                if !(radius_m.is_finite()
                    && radius_m.abs() > 1.0
                    && radius_m.abs() <= MAX_COORDINATE_M)
                {
                    return Err((
                        "steer.radius_m",
                        format!(
                            "must be finite with 1 m < |radius| <= {MAX_COORDINATE_M} m, got {radius_m}"
                        ),
                    ));
                }
                preview(*preview_s, *preview_min_m)?;
            }
        }
        if let Some(t) = &self.throttle {
            increasing("throttle.points", &t.points)?;
        }
        if let Some(b) = &self.brake {
            increasing("brake.points", &b.points)?;
            if b.points.iter().any(|p| p[1..].iter().any(|&v| v < 0.0)) {
                return Err(("brake.points", "brake pressures must be >= 0 Pa".into()));
            }
        }
        Ok(())
    }

    /// The same maneuver mirrored left to right (steering and paths negated).
    pub fn mirrored(&self) -> Self {
        let mut m = self.clone();
        m.steer = match &self.steer {
            SteerSpec::Step {
                start_s,
                amplitude_deg,
                ramp_s,
            } => SteerSpec::Step {
                start_s: *start_s,
                amplitude_deg: -amplitude_deg,
                ramp_s: *ramp_s,
            },
            SteerSpec::Sine {
                start_s,
                amplitude_deg,
                frequency_hz,
                cycles,
            } => SteerSpec::Sine {
                start_s: *start_s,
                amplitude_deg: -amplitude_deg,
                frequency_hz: *frequency_hz,
                cycles: *cycles,
            },
            SteerSpec::Pulse {
                start_s,
                amplitude_deg,
                width_s,
            } => SteerSpec::Pulse {
                start_s: *start_s,
                amplitude_deg: -amplitude_deg,
                width_s: *width_s,
            },
            SteerSpec::Ramp {
                start_s,
                rate_deg_per_s,
                max_deg,
            } => SteerSpec::Ramp {
                start_s: *start_s,
                rate_deg_per_s: -rate_deg_per_s,
                max_deg: -max_deg,
            },
            SteerSpec::SineWithDwell {
                start_s,
                frequency_hz,
                dwell_s,
                amplitude_deg,
                amplitude_factor,
            } => SteerSpec::SineWithDwell {
                start_s: *start_s,
                frequency_hz: *frequency_hz,
                dwell_s: *dwell_s,
                amplitude_deg: amplitude_deg.map(|a| -a),
                amplitude_factor: amplitude_factor.map(|a| -a),
            },
            SteerSpec::Points { points } => SteerSpec::Points {
                points: points.iter().map(|p| [p[0], -p[1]]).collect(),
            },
            SteerSpec::Path {
                points,
                preview_s,
                preview_min_m,
                gates,
            } => SteerSpec::Path {
                points: points.iter().map(|p| [p[0], -p[1]]).collect(),
                preview_s: *preview_s,
                preview_min_m: *preview_min_m,
                gates: gates.iter().map(|g| [g[0], g[1], -g[3], -g[2]]).collect(),
            },
            SteerSpec::Circle {
                radius_m,
                preview_s,
                preview_min_m,
            } => SteerSpec::Circle {
                radius_m: -radius_m,
                preview_s: *preview_s,
                preview_min_m: *preview_min_m,
            },
        };
        if let Some(b) = &mut m.brake {
            for p in &mut b.points {
                p.swap(1, 2);
                p.swap(3, 4);
            }
        }
        m
    }

    /// The open-loop steering-wheel angle at `t` [rad], or `None` for the closed-loop
    /// kinds (path, circle) and for a sine with dwell still given as a factor.
    pub fn open_loop_steer(&self, t: f64) -> Option<f64> {
        use std::f64::consts::PI;
        let deg = match &self.steer {
            SteerSpec::Step {
                start_s,
                amplitude_deg,
                ramp_s,
            } => amplitude_deg * ((t - start_s) / ramp_s).clamp(0.0, 1.0),
            SteerSpec::Sine {
                start_s,
                amplitude_deg,
                frequency_hz,
                cycles,
            } => {
                let tau = t - start_s;
                if tau <= 0.0 || tau >= cycles / frequency_hz {
                    0.0
                } else {
                    amplitude_deg * (2.0 * PI * frequency_hz * tau).sin()
                }
            }
            SteerSpec::Pulse {
                start_s,
                amplitude_deg,
                width_s,
            } => {
                let u = (t - start_s) / width_s;
                if (0.0..1.0).contains(&u) {
                    amplitude_deg * (1.0 - (2.0 * u - 1.0).abs())
                } else {
                    0.0
                }
            }
            SteerSpec::Ramp {
                start_s,
                rate_deg_per_s,
                max_deg,
            } => {
                let v = rate_deg_per_s * (t - start_s).max(0.0);
                if max_deg.abs() > 0.0 && v.abs() >= max_deg.abs() {
                    *max_deg
                } else {
                    v
                }
            }
            SteerSpec::SineWithDwell {
                start_s,
                frequency_hz,
                dwell_s,
                amplitude_deg,
                ..
            } => {
                let a = (*amplitude_deg)?;
                let tau = t - start_s;
                let period = 1.0 / frequency_hz;
                let w = 2.0 * PI * frequency_hz;
                if tau <= 0.0 {
                    0.0
                } else if tau < 0.75 * period {
                    a * (w * tau).sin()
                } else if tau < 0.75 * period + dwell_s {
                    -a
                } else if tau < period + dwell_s {
                    a * (w * (tau - dwell_s)).sin()
                } else {
                    0.0
                }
            }
            SteerSpec::Points { points } => interpolate::<2, 1>(points, t)[0],
            SteerSpec::Path { .. } | SteerSpec::Circle { .. } => return None,
        };
        Some(deg.to_radians())
    }

    /// Beginning and completion of the steering input [s], for the metrics.
    pub fn steer_window(&self) -> Option<(f64, f64)> {
        match &self.steer {
            SteerSpec::Step {
                start_s, ramp_s, ..
            } => Some((*start_s, start_s + ramp_s)),
            SteerSpec::Sine {
                start_s,
                frequency_hz,
                cycles,
                ..
            } => Some((*start_s, start_s + cycles / frequency_hz)),
            SteerSpec::Pulse {
                start_s, width_s, ..
            } => Some((*start_s, start_s + width_s)),
            SteerSpec::SineWithDwell {
                start_s,
                frequency_hz,
                dwell_s,
                ..
            } => Some((*start_s, start_s + 1.0 / frequency_hz + dwell_s)),
            SteerSpec::Ramp { start_s, .. } => Some((*start_s, self.duration_s)),
            SteerSpec::Points { points } => Some((points[0][0], points[points.len() - 1][0])),
            SteerSpec::Path { .. } | SteerSpec::Circle { .. } => None,
        }
    }

    /// Throttle from the time series at `t`, if one is given.
    pub fn throttle_at(&self, t: f64) -> Option<f64> {
        self.throttle
            .as_ref()
            .map(|s| interpolate::<2, 1>(&s.points, t)[0].clamp(0.0, 1.0))
    }

    /// Brake pressures [Pa] at `t` (zero without a series).
    pub fn brake_at(&self, t: f64) -> [f64; 4] {
        match &self.brake {
            Some(b) => interpolate(&b.points, t),
            None => [0.0; 4],
        }
    }
}

/// Linear interpolation in a table whose first column is time; `N - 1` values out.
fn interpolate<const N: usize, const M: usize>(points: &[[f64; N]], t: f64) -> [f64; M] {
    debug_assert_eq!(M + 1, N);
    let mut out = [0.0; M];
    let first = &points[0];
    let last = &points[points.len() - 1];
    let (lo, hi, u) = if t <= first[0] {
        (first, first, 0.0)
    } else if t >= last[0] {
        (last, last, 0.0)
    } else {
        let i = points.partition_point(|p| p[0] <= t);
        let (lo, hi) = (&points[i - 1], &points[i]);
        (lo, hi, (t - lo[0]) / (hi[0] - lo[0]))
    };
    for j in 0..M {
        out[j] = lo[j + 1] + u * (hi[j + 1] - lo[j + 1]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_built_in_maneuvers_parse() {
        for (name, _) in BUILT_IN {
            assert!(Maneuver::built_in(name).is_some(), "{name}");
        }
    }

    #[test]
    fn step_steer_is_the_papers_input() {
        let m = Maneuver::default_step_steer();
        assert_eq!(m.initial_speed_kmh, 100.0);
        assert_eq!(m.duration_s, 5.0);
        assert_eq!(m.open_loop_steer(0.99), Some(0.0));
        let mid = m.open_loop_steer(1.125).unwrap();
        assert!((mid - 50f64.to_radians()).abs() < 1e-12);
        assert_eq!(m.open_loop_steer(3.0), Some(100f64.to_radians()));
    }

    #[test]
    fn sine_with_dwell_holds_the_second_peak() {
        let text = r#"
name = "swd"
duration_s = 5.0
initial_speed_kmh = 80.0
[steer]
kind = "sine_with_dwell"
start_s = 1.0
frequency_hz = 0.7
dwell_s = 0.5
amplitude_deg = 100.0
"#;
        let m = Maneuver::from_toml_str(text, "swd.toml").unwrap();
        let peak1 = m.open_loop_steer(1.0 + 0.25 / 0.7).unwrap().to_degrees();
        assert!((peak1 - 100.0).abs() < 1e-9);
        let dwell = m
            .open_loop_steer(1.0 + 0.75 / 0.7 + 0.25)
            .unwrap()
            .to_degrees();
        assert!((dwell + 100.0).abs() < 1e-9);
        assert_eq!(m.open_loop_steer(1.0 + 1.0 / 0.7 + 0.5 + 0.01), Some(0.0));
        let (bos, cos) = m.steer_window().unwrap();
        assert!((cos - bos - (1.0 / 0.7 + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn runs_too_long_to_keep_in_memory_are_refused() {
        // Found by rt-plant/tests/fuzz_inputs.rs: `duration_s = 1e308` (or a tiny
        // step_s) loaded, and a run then sized its trace for usize::MAX steps (an
        // overflow panic in `steps + 1`, or an allocation failure).
        let base = "name = \"x\"\nduration_s = 5.0\ninitial_speed_kmh = 80.0\n[steer]\nkind = \"step\"\nstart_s = 1.0\namplitude_deg = 10.0\nramp_s = 0.25\n";
        for (from, to) in [
            ("duration_s = 5.0", "duration_s = 1e308"),
            ("duration_s = 5.0", "duration_s = 3600.001"),
            ("duration_s = 5.0", "duration_s = 5.0\nstep_s = 5e-324"),
        ] {
            let text = base.replacen(from, to, 1);
            let err = Maneuver::from_toml_str(&text, "long.toml")
                .unwrap_err()
                .to_string();
            assert!(err.starts_with("long.toml:2:14: `duration_s` is "), "{err}");
            assert!(err.contains("at most 3600000"), "{err}");
        }
        let text = base.replacen("duration_s = 5.0", "duration_s = 3600.0", 1);
        assert!(Maneuver::from_toml_str(&text, "long.toml").is_ok());
    }

    #[test]
    fn a_preview_that_overflows_is_refused() {
        // Found by rt-plant/tests/fuzz_inputs.rs: iso4138_circle with preview_s = 1e308
        // (iso3888_2_lane_change with a path point at y = 1e308) loaded, and the
        // driver's first command was a NaN steering angle.
        let (_, circle) = BUILT_IN
            .iter()
            .find(|(n, _)| *n == "iso4138_circle")
            .unwrap();
        let line = circle.lines().find(|l| l.starts_with("preview_s")).unwrap();
        let text = circle.replacen(line, "preview_s = 1e308", 1);
        let err = Maneuver::from_toml_str(&text, "c.toml")
            .unwrap_err()
            .to_string();
        let at = text.lines().position(|l| l == "preview_s = 1e308").unwrap() + 1;
        assert!(
            err.starts_with(&format!(
                "c.toml:{at}:13: `steer.preview_s` must be at most 60 s"
            )),
            "{err}"
        );
        let line = circle
            .lines()
            .find(|l| l.starts_with("preview_min_m"))
            .unwrap();
        let text = circle.replacen(line, "preview_min_m = 1e9", 1);
        let err = Maneuver::from_toml_str(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`steer.preview_min_m` must be at most 10000 m"),
            "{err}"
        );
        // The same for a path point at y = 1e308 (the lane change) and a circle radius.
        let line = circle.lines().find(|l| l.starts_with("radius_m")).unwrap();
        let text = circle.replacen(line, "radius_m = 1e308", 1);
        let err = Maneuver::from_toml_str(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`steer.radius_m` must be finite with 1 m"),
            "{err}"
        );
        let (_, lane) = BUILT_IN
            .iter()
            .find(|(n, _)| *n == "iso3888_2_lane_change")
            .unwrap();
        let text = lane.replacen("[20.0, 0.0]", "[20.0, 1e308]", 1);
        assert_ne!(&text, lane);
        let err = Maneuver::from_toml_str(&text, "l.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`steer.points` coordinates must be within"),
            "{err}"
        );
        let m = Maneuver::from_toml_str(lane, "l.toml").unwrap();
        let mut driver = crate::driver::Driver::new(&m, 2.6, 16.0, 0.2);
        let view = crate::driver::DriverView {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            speed: 22.0,
        };
        assert!(driver.command(0.0, &view, 0.001).steer_sw.is_finite());
    }

    #[test]
    fn bad_maneuver_names_the_key_and_line() {
        let text = "name = \"x\"\nduration_s = -5.0\ninitial_speed_kmh = 80.0\n[steer]\nkind = \"step\"\nstart_s = 1.0\namplitude_deg = 10.0\nramp_s = 0.25\n";
        let err = Maneuver::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("bad.toml:2:"), "{err}");
        assert!(err.contains("duration_s"), "{err}");
        let text = "name = \"x\"\nduration_s = 5.0\ninitial_speed_kmh = 80.0\n[steer]\nkind = \"step\"\nstart_s = 1.0\namplitude_deg = 10.0\nramp_s = 0.25\nwobble = 3\n";
        let err = Maneuver::from_toml_str(text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("bad.toml:") && err.contains("wobble"), "{err}");
    }
}
