//! Sensor models between the plant's true values and what a sensor puts on the bus:
//! offset, Gaussian noise and delay per signal, each channel its own named stream of
//! the rig's one generator ([`can_port::rng::SeededRng`]) seeded from the file's seed.
//! Quantisation is the DBC
//! scaling's and happens when the frame is encoded.
//!
//! Use: build a [`SensorModel`] once for the rate it will be sampled at, then call
//! [`SensorModel::apply`] once per sample; it allocates nothing after construction.
//! Same seed, same sample sequence, same output bits.

use can_port::rng::SeededRng;
use serde::Deserialize;

use crate::error::{ParamError, located, parse_toml, read_file};
use crate::vehicle::Sensors;

/// One channel's imperfections, in the signal's SI unit (rad, rad/s, m/s^2).
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelParams {
    /// Constant offset added to the true value.
    #[serde(default)]
    pub offset: f64,
    /// Standard deviation of white Gaussian noise.
    #[serde(default)]
    pub noise_std: f64,
    /// Pure delay [s], rounded to whole samples.
    #[serde(default)]
    pub delay_s: f64,
}

/// The sensor models of the rig's signals (all default to perfect).
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// PRNG seed; each channel derives its own stream from it.
    #[serde(default)]
    pub seed: u64,
    /// Steering-wheel angle [rad].
    #[serde(default)]
    pub steer_sw: ChannelParams,
    /// Yaw rate [rad/s].
    #[serde(default)]
    pub yaw_rate: ChannelParams,
    /// Lateral acceleration [m/s^2].
    #[serde(default)]
    pub lateral_acceleration: ChannelParams,
    /// Longitudinal acceleration [m/s^2].
    #[serde(default)]
    pub longitudinal_acceleration: ChannelParams,
    /// Every wheel speed [rad/s] (each wheel its own noise stream).
    #[serde(default)]
    pub wheel_speed: ChannelParams,
}

impl SensorParams {
    /// Parses a sensor-model file (`seed = 1`, `[yaw_rate] noise_std = 0.002`, ...);
    /// `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ParamError> {
        let p: Self = parse_toml(text, file)?;
        for (key, c) in [
            ("steer_sw", &p.steer_sw),
            ("yaw_rate", &p.yaw_rate),
            ("lateral_acceleration", &p.lateral_acceleration),
            ("longitudinal_acceleration", &p.longitudinal_acceleration),
            ("wheel_speed", &p.wheel_speed),
        ] {
            let bad = !(c.offset.is_finite()
                && c.noise_std.is_finite()
                && c.noise_std >= 0.0
                && c.delay_s.is_finite()
                && (0.0..=1.0).contains(&c.delay_s));
            if bad {
                let message = "needs finite offset, noise_std >= 0 and delay_s in 0..=1 s";
                return Err(located(text, file, (key, message.into())));
            }
        }
        Ok(p)
    }

    /// Reads a sensor-model file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, ParamError> {
        let (text, file) = read_file(path)?;
        Self::from_toml_str(&text, &file)
    }
}

/// One signal's model with its delay line.
#[derive(Debug, Clone)]
struct Channel {
    params: ChannelParams,
    rng: SeededRng,
    line: Vec<f64>,
    head: usize,
    filled: bool,
}

impl Channel {
    fn new(params: ChannelParams, rng: SeededRng, sample_period_s: f64) -> Self {
        let delay = if sample_period_s > 0.0 {
            (params.delay_s / sample_period_s).round().max(0.0) as usize
        } else {
            0
        };
        Self {
            params,
            rng,
            line: vec![0.0; delay],
            head: 0,
            filled: false,
        }
    }

    fn apply(&mut self, truth: f64) -> f64 {
        let noise = if self.params.noise_std > 0.0 {
            self.params.noise_std * self.rng.standard_normal()
        } else {
            0.0
        };
        let sensed = truth + self.params.offset + noise;
        if self.line.is_empty() {
            return sensed;
        }
        if !self.filled {
            // Before the line has filled, the sensor reports its first value.
            self.line.fill(sensed);
            self.filled = true;
        }
        let out = self.line[self.head];
        self.line[self.head] = sensed;
        self.head = (self.head + 1) % self.line.len();
        out
    }
}

/// The sensor models of one run.
#[derive(Debug, Clone)]
pub struct SensorModel {
    steer_sw: Channel,
    yaw_rate: Channel,
    lateral: Channel,
    longitudinal: Channel,
    wheels: [Channel; 4],
}

impl SensorModel {
    /// Models sampled every `sample_period_s` seconds.
    pub fn new(params: &SensorParams, sample_period_s: f64) -> Self {
        // Each channel its own named stream of the run's seed.
        let channel = |p: ChannelParams, name: &str| {
            Channel::new(p, SeededRng::for_stream(params.seed, name), sample_period_s)
        };
        Self {
            steer_sw: channel(params.steer_sw, "sensor.steer_sw"),
            yaw_rate: channel(params.yaw_rate, "sensor.yaw_rate"),
            lateral: channel(params.lateral_acceleration, "sensor.lateral_acceleration"),
            longitudinal: channel(
                params.longitudinal_acceleration,
                "sensor.longitudinal_acceleration",
            ),
            wheels: [
                channel(params.wheel_speed, "sensor.wheel_speed_fl"),
                channel(params.wheel_speed, "sensor.wheel_speed_fr"),
                channel(params.wheel_speed, "sensor.wheel_speed_rl"),
                channel(params.wheel_speed, "sensor.wheel_speed_rr"),
            ],
        }
    }

    /// The sensed values for one sample of the true ones (speed and sideslip, which no
    /// sensor of the rig measures, pass through).
    pub fn apply(&mut self, truth: &Sensors) -> Sensors {
        let mut wheel_speed = truth.wheel_speed;
        for (w, ch) in wheel_speed.iter_mut().zip(&mut self.wheels) {
            *w = ch.apply(*w);
        }
        Sensors {
            yaw_rate: self.yaw_rate.apply(truth.yaw_rate),
            lateral_acceleration: self.lateral.apply(truth.lateral_acceleration),
            longitudinal_acceleration: self.longitudinal.apply(truth.longitudinal_acceleration),
            steer_sw: self.steer_sw.apply(truth.steer_sw),
            wheel_speed,
            speed: truth.speed,
            sideslip: truth.sideslip,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(r: f64) -> Sensors {
        Sensors {
            yaw_rate: r,
            ..Sensors::default()
        }
    }

    #[test]
    fn the_shipped_example_file_loads_with_its_values() {
        let p = SensorParams::from_toml_str(
            include_str!("../../data/ecu/sensors_example.toml"),
            "sensors_example.toml",
        )
        .expect("the example loads");
        assert_eq!(p.seed, 1);
        assert_eq!(p.yaw_rate.offset, 0.0009);
        assert_eq!(p.yaw_rate.delay_s, 0.005);
        assert_eq!(p.wheel_speed.noise_std, 0.05);
        assert_eq!(p.longitudinal_acceleration, ChannelParams::default());
    }

    #[test]
    fn file_errors_are_located() {
        let p = SensorParams::from_toml_str("seed = 3\n[yaw_rate]\nnoise_std = 0.01\n", "s.toml")
            .unwrap();
        assert_eq!(p.seed, 3);
        assert_eq!(p.yaw_rate.noise_std, 0.01);
        let err = SensorParams::from_toml_str("[yaw_rate]\nnoise = 0.01\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("s.toml:2:") && err.contains("noise"),
            "{err}"
        );
        let err = SensorParams::from_toml_str("[yaw_rate]\nnoise_std = -1.0\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("s.toml:") && err.contains("yaw_rate"),
            "{err}"
        );
    }

    #[test]
    fn perfect_by_default() {
        let mut m = SensorModel::new(&SensorParams::default(), 0.01);
        for k in 0..10 {
            let t = truth(k as f64);
            assert_eq!(m.apply(&t), t);
        }
    }

    #[test]
    fn offset_and_delay() {
        let params = SensorParams {
            yaw_rate: ChannelParams {
                offset: 0.5,
                noise_std: 0.0,
                delay_s: 0.03,
            },
            ..SensorParams::default()
        };
        let mut m = SensorModel::new(&params, 0.01);
        let out: Vec<f64> = (0..6).map(|k| m.apply(&truth(k as f64)).yaw_rate).collect();
        // Three samples of delay; the first value fills the line.
        assert_eq!(out, vec![0.5, 0.5, 0.5, 0.5, 1.5, 2.5]);
    }

    #[test]
    fn noise_is_seeded_and_has_its_deviation() {
        let params = SensorParams {
            seed: 7,
            yaw_rate: ChannelParams {
                noise_std: 0.01,
                ..ChannelParams::default()
            },
            ..SensorParams::default()
        };
        let run = |p: &SensorParams| {
            let mut m = SensorModel::new(p, 0.01);
            (0..4000)
                .map(|_| m.apply(&truth(0.0)).yaw_rate)
                .collect::<Vec<_>>()
        };
        let a = run(&params);
        assert_eq!(a, run(&params));
        let b = run(&SensorParams { seed: 8, ..params });
        assert_ne!(a, b);
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        let std = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        assert!(mean.abs() < 0.001, "{mean}");
        assert!((std - 0.01).abs() < 0.0005, "{std}");
    }
}
