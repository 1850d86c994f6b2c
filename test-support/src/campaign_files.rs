//! Readers of a campaign's output files, for the campaign tests of the library and of
//! the command line: results.csv as rows, the loss maps as matrices, the files of a
//! folder, summary.json without its timing fields, and a small XML well-formedness
//! check for the SVG maps.

use std::path::{Path, PathBuf};

use serde_json::Value;

/// A fresh temporary folder for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("campaign_test_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Writes `text` as `campaign.toml` in `dir`; returns its path.
pub fn write_campaign(dir: &Path, text: &str) -> String {
    let path = dir.join("campaign.toml");
    std::fs::write(&path, text).expect("write campaign");
    path.display().to_string()
}

/// results.csv as rows of column name -> text.
pub fn read_rows(dir: &Path) -> (String, Vec<Vec<(String, String)>>) {
    let text = std::fs::read_to_string(dir.join("results.csv")).expect("results.csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "ragged row: {l}");
            header
                .iter()
                .cloned()
                .zip(cells.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect();
    (text, rows)
}

/// The cell of `key` in a row.
pub fn cell<'a>(row: &'a [(String, String)], key: &str) -> &'a str {
    row.iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
        .unwrap_or_else(|| panic!("no column {key}"))
}

/// The cell of `key` as a number.
pub fn num(row: &[(String, String)], key: &str) -> f64 {
    let v = cell(row, key);
    v.parse()
        .unwrap_or_else(|e| panic!("column {key} = {v:?} is not a number: {e}"))
}

/// results.csv's loss columns, in the paper's order.
pub const LOSS_COLUMNS: [&str; 4] = [
    "max_yaw_rate_loss_pct",
    "max_sideslip_loss_pct",
    "min_sideslip_loss_pct",
    "max_lateral_acceleration_loss_pct",
];

/// The largest loss magnitude of a row [%].
pub fn largest_loss(row: &[(String, String)]) -> f64 {
    LOSS_COLUMNS
        .iter()
        .map(|k| num(row, k).abs())
        .fold(0.0, f64::max)
}

/// Every output file but summary.json, by name.
pub fn output_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("out dir")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.file_name().is_some_and(|n| n != "summary.json"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).expect("read output"),
            )
        })
        .collect();
    files.sort();
    files
}

/// summary.json without what may differ between equal runs (timing, thread count).
pub fn summary_without_timing(dir: &Path) -> Value {
    let mut v: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    for key in ["wall_time_s", "runs_per_s", "threads"] {
        v.as_object_mut().expect("object").remove(key);
    }
    v
}

/// A loss map CSV: (x values, y values, cells[y][x]).
/// A loss map: (x values, y values, cells[y][x]; `None` not run).
pub type Matrix = (Vec<String>, Vec<String>, Vec<Vec<Option<f64>>>);

/// Reads a loss map CSV.
pub fn read_map(path: &Path) -> Matrix {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("map header")
        .split(',')
        .map(str::to_string)
        .collect();
    let xs = header[1..].to_vec();
    let mut ys = Vec::new();
    let mut cells = Vec::new();
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        assert_eq!(c.len(), header.len(), "ragged map row: {l}");
        ys.push(c[0].to_string());
        cells.push(
            c[1..]
                .iter()
                .map(|v| (!v.is_empty()).then(|| v.parse::<f64>().expect("map cell")))
                .collect(),
        );
    }
    (xs, ys, cells)
}

/// Checks that `text` is one well-formed XML element (tags nest and close, attributes
/// are quoted, `&` starts a known entity, no stray `<`); returns the element names seen.
pub fn check_xml(text: &str) -> Vec<String> {
    fn check_entities(s: &str, at: &str) {
        let mut rest = s;
        while let Some(i) = rest.find('&') {
            let tail = &rest[i + 1..];
            let end = tail
                .find(';')
                .unwrap_or_else(|| panic!("unterminated entity in {at}"));
            let name = &tail[..end];
            let known = ["amp", "lt", "gt", "quot", "apos"].contains(&name)
                || name.strip_prefix('#').is_some_and(|n| {
                    n.strip_prefix('x').map_or_else(
                        || n.parse::<u32>().is_ok(),
                        |h| u32::from_str_radix(h, 16).is_ok(),
                    )
                });
            assert!(known, "unknown entity &{name}; in {at}");
            rest = &tail[end + 1..];
        }
        assert!(!s.contains('<'), "stray '<' in {at}");
    }
    let mut stack: Vec<String> = Vec::new();
    let mut names = Vec::new();
    let mut rest = text.trim();
    let mut roots = 0;
    while !rest.is_empty() {
        let Some(lt) = rest.find('<') else {
            assert!(!stack.is_empty(), "text outside the root: {rest:.40}");
            check_entities(rest, "text");
            break;
        };
        let (content, tail) = rest.split_at(lt);
        if !content.trim().is_empty() {
            assert!(!stack.is_empty(), "text outside the root: {content:.40}");
        }
        check_entities(content, "text");
        let gt = tail.find('>').expect("unclosed tag");
        let tag = &tail[1..gt];
        rest = &tail[gt + 1..];
        if let Some(name) = tag.strip_prefix('/') {
            let open = stack
                .pop()
                .unwrap_or_else(|| panic!("</{name}> without a start"));
            assert_eq!(open, name.trim(), "</{name}> closes <{open}>");
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
        let name = &body[..name_end];
        assert!(
            !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_:.".contains(c)),
            "bad element name {name:?}"
        );
        // Attributes: name="value" pairs, each name once.
        let mut attrs = body[name_end..].trim();
        let mut seen = Vec::new();
        while !attrs.is_empty() {
            let eq = attrs
                .find('=')
                .unwrap_or_else(|| panic!("attribute without value in <{name}>"));
            let attr = attrs[..eq].trim();
            assert!(
                !attr.is_empty() && !attr.contains(char::is_whitespace),
                "bad attribute {attr:?}"
            );
            assert!(!seen.contains(&attr), "attribute {attr} twice in <{name}>");
            seen.push(attr);
            let after = attrs[eq + 1..].trim_start();
            let quote = after.chars().next().expect("attribute value");
            assert!(
                quote == '"' || quote == '\'',
                "unquoted attribute {attr} in <{name}>"
            );
            let close = after[1..]
                .find(quote)
                .expect("unterminated attribute value");
            check_entities(&after[1..1 + close], "an attribute");
            attrs = after[close + 2..].trim_start();
        }
        if stack.is_empty() {
            roots += 1;
        }
        names.push(name.to_string());
        if !self_closing {
            stack.push(name.to_string());
        }
    }
    assert!(stack.is_empty(), "unclosed elements: {stack:?}");
    assert_eq!(roots, 1, "one root element");
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xml_checker_refuses_broken_xml() {
        assert_eq!(
            check_xml("<svg a=\"1\"><g><title>x &amp; y</title></g></svg>").len(),
            3
        );
        for broken in [
            "<svg><g></svg>",
            "<svg a=1></svg>",
            "<svg><title>a & b</title></svg>",
            "<svg></svg><svg></svg>",
            "<svg a=\"1\" a=\"2\"></svg>",
        ] {
            assert!(
                std::panic::catch_unwind(|| check_xml(broken)).is_err(),
                "accepted {broken}"
            );
        }
    }
}
