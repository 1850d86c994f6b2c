//! The rig's output files: written whole to a temporary name beside the final one and
//! renamed, so a reader (or a kill at any moment) never sees a half-written file under
//! a final name; and the CSV forms the commands share.

use std::fmt::Write as _;
use std::fs;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use rt_plant::ecu::VdcOutput;
use rt_plant::plant_loop::{PlantIo, Record, record};

use crate::closed_loop::VdcStep;
use crate::error::{Result, RigError};

/// Writes `bytes` to `path` atomically: to `.NAME.partial` in the same folder, synced,
/// then renamed over `path`. On an error (a full disk) the temporary file is removed
/// and nothing is left under the final name that was not there before.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let partial = partial_path(path);
    let written = (|| -> std::io::Result<()> {
        let mut f = fs::File::create(&partial)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&partial, path)
    })();
    written.map_err(|e| {
        let _ = fs::remove_file(&partial);
        RigError::write(path, e)
    })
}

/// The temporary name [`write_atomic`] writes `path` under first.
pub fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.partial"))
}

/// Creates the folder `dir` (and its parents).
pub fn create_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| RigError::write(dir, e))
}

/// The plant's records as `trace.csv`: the record columns of `bench rig plant`
/// ([`record::csv_header`]) plus the vehicle's true sideslip [rad].
pub fn trace_csv(io: &PlantIo, records: &[Record]) -> String {
    let mut text = record::csv_header(io);
    text.push_str(",sideslip_rad\n");
    let tx_count = io.tx_names().count();
    let recorded_count = io.recorded_names().len();
    let mut line = String::with_capacity(1024);
    for r in records {
        line.clear();
        r.write_csv(tx_count, recorded_count, &mut line);
        text.push_str(line.trim_end_matches('\n'));
        let _ = writeln!(text, ",{}", r.out.sensors.sideslip);
    }
    text
}

/// The header of the VDC's step log (`vdc.csv`, `bench ecu sim --ecu-out`, `bench ecu
/// vdc --log`): one line per control step.
pub const VDC_CSV_HEADER: &str = "t_s,mode,active,intervention,degraded,yaw_rate_target_rad_s,\
brake_fl_pa,brake_fr_pa,brake_rl_pa,brake_rr_pa,missing_bits,held_bits,yaw_rate_rad_s,\
steer_sw_rad,speed_m_s,sideslip_rad,yaw_moment_nm";

/// Appends one VDC step at `t_s` as a line of the step log.
pub fn vdc_csv_line(t_s: f64, o: &VdcOutput, line: &mut String) {
    let u = &o.used;
    let _ = writeln!(
        line,
        "{t_s},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        o.mode.raw(),
        u8::from(o.active),
        u8::from(o.intervention),
        u8::from(o.degraded),
        o.yaw_rate_target,
        o.brake_pa[0],
        o.brake_pa[1],
        o.brake_pa[2],
        o.brake_pa[3],
        o.missing.bits(),
        o.held.bits(),
        u.yaw_rate,
        u.steer_sw,
        u.speed,
        u.sideslip,
        u.yaw_moment,
    );
}

/// The VDC's steps as a whole step log.
pub fn vdc_csv(steps: &[VdcStep]) -> String {
    let mut text = String::with_capacity(64 * (steps.len() + 1));
    text.push_str(VDC_CSV_HEADER);
    text.push('\n');
    for s in steps {
        vdc_csv_line(s.t.as_secs_f64(), &s.out, &mut text);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_whole_and_leaves_no_partial() {
        let dir = std::env::temp_dir().join(format!("rig-files-{}", std::process::id()));
        create_dir(&dir).unwrap();
        let path = dir.join("summary.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new text").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new text");
        assert!(!partial_path(&path).exists());
        // A folder where the file should be: the error names the file, the old
        // contents of the folder are untouched and no partial file remains.
        let blocked = dir.join("blocked");
        create_dir(&blocked).unwrap();
        let err = write_atomic(&blocked, b"x").unwrap_err().to_string();
        assert!(
            err.starts_with(&format!("cannot write {}", blocked.display())),
            "{err}"
        );
        assert!(blocked.is_dir());
        assert!(!partial_path(&blocked).exists());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_step_log_has_one_field_per_column() {
        let step = VdcStep {
            t: std::time::Duration::from_millis(10),
            out: VdcOutput::default(),
        };
        let text = vdc_csv(&[step, step]);
        let columns = VDC_CSV_HEADER.split(',').count();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        for l in &lines[1..] {
            assert_eq!(l.split(',').count(), columns, "{l}");
            assert!(l.starts_with("0.01,"), "{l}");
        }
    }
}
