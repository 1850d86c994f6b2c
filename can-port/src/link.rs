//! CAN interfaces as links: their state and their settings through netlink, and
//! bringing them up as a rig file asks.
//!
//! A real controller (SJA1000, MCP2515, an FD controller) refuses to come up until its
//! bit timing is set (the kernel says "bit-timing not yet defined"); it then reports
//! its controller state (error active, warning, passive, bus-off) and its error
//! counters. A virtual interface (vcan) has none of these. [`bring_up`] reads what an
//! interface has, compares it with the [`LinkSettings`] asked for, changes what
//! differs when it may (it needs CAP_NET_ADMIN; the interface goes down for the
//! change) and refuses with a message naming each difference when it may not. No
//! iproute2 is involved: busybox's `ip` cannot set a bitrate, and the bench must not
//! depend on a shell tool for its own bring-up.

use std::fmt::Write as _;

use socketcan::nl::{CanInterface, CanState};

/// What a rig file asks of one interface; `None` leaves a setting as it is.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkSettings {
    /// Nominal bit rate [bit/s].
    pub bitrate: Option<u32>,
    /// Nominal sample point, 0..1 (0.875 = 87.5 %).
    pub sample_point: Option<f64>,
    /// CAN FD data-phase bit rate [bit/s].
    pub data_bitrate: Option<u32>,
    /// Data-phase sample point, 0..1.
    pub data_sample_point: Option<f64>,
    /// Automatic restart after bus-off [ms] (0: no automatic restart).
    pub restart_ms: Option<u32>,
    /// Transmit queue length of the interface [frames].
    pub txqueuelen: Option<u32>,
}

/// A controller's error state (`IFLA_CAN_STATE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerState {
    /// Both error counters below 96.
    ErrorActive,
    /// A counter at 96 or above.
    ErrorWarning,
    /// A counter at 128 or above: the controller no longer sends active error flags.
    ErrorPassive,
    /// The transmit counter passed 255: the controller is off the bus.
    BusOff,
    /// The controller is stopped (the interface is down).
    Stopped,
    /// The controller sleeps.
    Sleeping,
}

impl ControllerState {
    fn of(s: CanState) -> Self {
        match s {
            CanState::ErrorActive => Self::ErrorActive,
            CanState::ErrorWarning => Self::ErrorWarning,
            CanState::ErrorPassive => Self::ErrorPassive,
            CanState::BusOff => Self::BusOff,
            CanState::Stopped => Self::Stopped,
            CanState::Sleeping => Self::Sleeping,
        }
    }

    /// `error_active`, `bus_off`, ...
    pub fn name(self) -> &'static str {
        match self {
            Self::ErrorActive => "error_active",
            Self::ErrorWarning => "error_warning",
            Self::ErrorPassive => "error_passive",
            Self::BusOff => "bus_off",
            Self::Stopped => "stopped",
            Self::Sleeping => "sleeping",
        }
    }
}

/// What an interface is and has, read from the kernel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LinkState {
    /// The interface.
    pub name: String,
    /// Whether it has bit timing (a controller) or not (vcan).
    pub controller: bool,
    /// Whether it is up.
    pub up: bool,
    /// Whether it takes CAN FD frames (MTU 72).
    pub fd: bool,
    /// The controller's error state, when it reports one.
    pub state: Option<ControllerState>,
    /// Nominal bit rate [bit/s], when set.
    pub bitrate: Option<u32>,
    /// Nominal sample point, 0..1, when set.
    pub sample_point: Option<f64>,
    /// Data-phase bit rate [bit/s], when set.
    pub data_bitrate: Option<u32>,
    /// Automatic restart after bus-off [ms].
    pub restart_ms: Option<u32>,
    /// Transmit queue length [frames].
    pub txqueuelen: Option<u32>,
    /// Transmit and receive error counters, when the controller reports them.
    pub berr: Option<(u16, u16)>,
}

/// Why an interface could not be read or brought up.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// No interface of that name.
    #[error("CAN interface {name} does not exist")]
    Missing {
        /// The interface.
        name: String,
    },
    /// The kernel refused a query or a change.
    #[error("CAN interface {name}: {what}: {reason}")]
    Netlink {
        /// The interface.
        name: String,
        /// What was tried.
        what: String,
        /// What the kernel said.
        reason: String,
    },
    /// The interface's settings differ from those asked, and the bench may not change
    /// them (or the change did not take).
    #[error("CAN interface {name}: {differences}{hint}")]
    Differs {
        /// The interface.
        name: String,
        /// Each difference, "bitrate 250000 (asked 500000)", joined.
        differences: String,
        /// What to do about it.
        hint: String,
    },
}

/// Whether [`bring_up`] may change an interface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// Set what differs (needs CAP_NET_ADMIN).
    Allowed,
    /// Only check; a difference is an error.
    Forbidden,
}

fn sample_point_of(tenths: u32) -> Option<f64> {
    (tenths > 0).then(|| f64::from(tenths) / 1000.0)
}

fn tenths_of(sample_point: f64) -> u32 {
    (sample_point * 1000.0).round().clamp(0.0, 999.0) as u32
}

fn txqueuelen(name: &str) -> Option<u32> {
    std::fs::read_to_string(format!("/sys/class/net/{name}/tx_queue_len"))
        .ok()
        .and_then(|s| s.trim().parse().ok())
}

/// Reads `name`'s state.
pub fn link_state(name: &str) -> Result<LinkState, LinkError> {
    let iface = open(name)?;
    let d = iface
        .details()
        .map_err(|e| netlink(name, "reading its details", e))?;
    let can = &d.can;
    Ok(LinkState {
        name: name.to_string(),
        controller: can.bit_timing_const.is_some(),
        up: d.is_up,
        fd: matches!(d.mtu, Some(socketcan::nl::Mtu::Fd)),
        state: can.state.map(ControllerState::of),
        bitrate: can.bit_timing.map(|t| t.bitrate).filter(|&b| b > 0),
        sample_point: can.bit_timing.and_then(|t| sample_point_of(t.sample_point)),
        data_bitrate: can.data_bit_timing.map(|t| t.bitrate).filter(|&b| b > 0),
        restart_ms: can.restart_ms,
        txqueuelen: txqueuelen(name),
        berr: can.berr_counter.map(|b| (b.txerr, b.rxerr)),
    })
}

fn open(name: &str) -> Result<CanInterface, LinkError> {
    if !std::path::Path::new("/sys/class/net").join(name).exists() {
        return Err(LinkError::Missing {
            name: name.to_string(),
        });
    }
    CanInterface::open(name).map_err(|e| netlink(name, "opening it", e))
}

fn netlink(name: &str, what: &str, e: impl std::fmt::Display) -> LinkError {
    LinkError::Netlink {
        name: name.to_string(),
        what: what.to_string(),
        reason: e.to_string(),
    }
}

/// The settings of `want` that `have` does not match, in words.
pub fn differences(have: &LinkState, want: &LinkSettings) -> Vec<String> {
    let mut out = Vec::new();
    let mut differ = |what: &str, have: String, want: String| {
        out.push(format!("{what} {have} (asked {want})"));
    };
    let show = |v: Option<u32>| v.map_or("unset".into(), |v| v.to_string());
    if have.controller {
        if let Some(b) = want.bitrate
            && have.bitrate != Some(b)
        {
            differ("bitrate", show(have.bitrate), b.to_string());
        }
        if let Some(sp) = want.sample_point
            && have.sample_point.map(tenths_of) != Some(tenths_of(sp))
        {
            differ(
                "sample point",
                have.sample_point
                    .map_or("unset".into(), |v| format!("{v:.3}")),
                format!("{sp:.3}"),
            );
        }
        if let Some(b) = want.data_bitrate
            && have.data_bitrate != Some(b)
        {
            differ("data bitrate", show(have.data_bitrate), b.to_string());
        }
        if let Some(r) = want.restart_ms
            && have.restart_ms != Some(r)
        {
            differ("restart-ms", show(have.restart_ms), r.to_string());
        }
    }
    if let Some(q) = want.txqueuelen
        && have.txqueuelen != Some(q)
    {
        differ("txqueuelen", show(have.txqueuelen), q.to_string());
    }
    if !have.up {
        out.push("down".to_string());
    }
    out
}

/// Brings `name` up with `want`: reads its state; when something differs, sets it
/// (with `change` allowed; the interface goes down for it) or refuses naming each
/// difference. Settings a virtual interface does not have (bit timing, restart) are
/// not asked of it. Returns the state read back after the change.
pub fn bring_up(name: &str, want: &LinkSettings, change: Change) -> Result<LinkState, LinkError> {
    let have = link_state(name)?;
    let diff = differences(&have, want);
    if diff.is_empty() {
        return Ok(have);
    }
    if change == Change::Forbidden {
        let mut hint = String::from("; the rig file does not let the bench change it");
        if have.controller && have.bitrate.is_none() {
            let _ = write!(
                hint,
                " (a controller stays down until its bit timing is set: let the bench set it, \
                 or `ip link set {name} type can bitrate N`)"
            );
        }
        return Err(LinkError::Differs {
            name: name.to_string(),
            differences: diff.join(", "),
            hint,
        });
    }
    let iface = open(name)?;
    let settings_differ = diff.iter().any(|d| d != "down");
    if settings_differ && have.up {
        iface
            .bring_down()
            .map_err(|e| netlink(name, "bringing it down to change it", e))?;
    }
    if have.controller {
        if let Some(b) = want.bitrate
            && (have.bitrate != Some(b)
                || want
                    .sample_point
                    .is_some_and(|sp| have.sample_point.map(tenths_of) != Some(tenths_of(sp))))
        {
            iface
                .set_bitrate(b, want.sample_point.map(tenths_of))
                .map_err(|e| netlink(name, &format!("setting bitrate {b}"), e))?;
        }
        if let Some(b) = want.data_bitrate
            && have.data_bitrate != Some(b)
        {
            iface
                .set_data_bitrate(b, want.data_sample_point.map(tenths_of))
                .map_err(|e| netlink(name, &format!("setting data bitrate {b}"), e))?;
        }
        if let Some(r) = want.restart_ms
            && have.restart_ms != Some(r)
        {
            iface
                .set_restart_ms(r)
                .map_err(|e| netlink(name, &format!("setting restart-ms {r}"), e))?;
        }
    }
    if let Some(q) = want.txqueuelen
        && have.txqueuelen != Some(q)
    {
        set_txqueuelen(name, q)?;
    }
    iface
        .bring_up()
        .map_err(|e| netlink(name, "bringing it up", e))?;
    let after = link_state(name)?;
    let left = differences(&after, want);
    if left.is_empty() {
        Ok(after)
    } else {
        Err(LinkError::Differs {
            name: name.to_string(),
            differences: left.join(", "),
            hint: "; still so after the bench changed it (does the controller support it?)".into(),
        })
    }
}

/// Sets the transmit queue length (`SIOCSIFTXQLEN`; needs CAP_NET_ADMIN).
fn set_txqueuelen(name: &str, len: u32) -> Result<(), LinkError> {
    let fail = |reason: String| netlink(name, &format!("setting txqueuelen {len}"), reason);
    // SAFETY: a plain datagram socket for the ioctl; closed below.
    let fd = unsafe { libc::socket(libc::AF_INET, libc::SOCK_DGRAM, 0) };
    if fd < 0 {
        return Err(fail(std::io::Error::last_os_error().to_string()));
    }
    // SAFETY: an all-zero ifreq is valid; the name is copied NUL-terminated below.
    let mut req: libc::ifreq = unsafe { core::mem::zeroed() };
    let bytes = name.as_bytes();
    if bytes.len() >= req.ifr_name.len() {
        // SAFETY: `fd` is the socket opened above.
        unsafe { libc::close(fd) };
        return Err(fail("name too long".into()));
    }
    for (dst, &src) in req.ifr_name.iter_mut().zip(bytes) {
        *dst = src as libc::c_char;
    }
    req.ifr_ifru.ifru_metric = i32::try_from(len).unwrap_or(i32::MAX);
    // SAFETY: `req` is a valid ifreq with its name set; SIOCSIFTXQLEN reads the queue
    // length from `ifr_qlen`, which shares the union with `ifr_metric`.
    let rc = unsafe { libc::ioctl(fd, libc::SIOCSIFTXQLEN as _, &req) };
    let err = std::io::Error::last_os_error();
    // SAFETY: `fd` is the socket opened above.
    unsafe { libc::close(fd) };
    if rc == 0 {
        Ok(())
    } else {
        Err(fail(err.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> LinkState {
        LinkState {
            name: "can0".into(),
            controller: true,
            up: true,
            fd: false,
            state: Some(ControllerState::ErrorActive),
            bitrate: Some(500_000),
            sample_point: Some(0.875),
            data_bitrate: None,
            restart_ms: Some(100),
            txqueuelen: Some(10),
            berr: Some((0, 0)),
        }
    }

    #[test]
    fn differences_name_each_setting_that_does_not_match() {
        let want = LinkSettings {
            bitrate: Some(500_000),
            sample_point: Some(0.875),
            restart_ms: Some(100),
            txqueuelen: Some(10),
            ..LinkSettings::default()
        };
        assert!(differences(&state(), &want).is_empty());
        let other = LinkSettings {
            bitrate: Some(250_000),
            txqueuelen: Some(100),
            ..want
        };
        assert_eq!(
            differences(&state(), &other),
            ["bitrate 500000 (asked 250000)", "txqueuelen 10 (asked 100)"]
        );
        let mut down = state();
        down.up = false;
        down.bitrate = None;
        down.sample_point = None;
        assert_eq!(
            differences(&down, &want),
            [
                "bitrate unset (asked 500000)",
                "sample point unset (asked 0.875)",
                "down"
            ]
        );
        // A virtual interface has no bit timing to ask for.
        let vcan = LinkState {
            controller: false,
            bitrate: None,
            sample_point: None,
            restart_ms: None,
            state: None,
            berr: None,
            ..state()
        };
        assert!(differences(&vcan, &want).is_empty());
    }

    #[test]
    fn a_missing_interface_is_named() {
        let err = link_state("nosuchcan9").unwrap_err().to_string();
        assert_eq!(err, "CAN interface nosuchcan9 does not exist");
    }
}
