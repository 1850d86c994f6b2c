//! Fuzzing the campaign file: the shipped campaigns (deploy/campaigns/*.toml), mutated
//! (byte flips, truncation, TOML-significant text, duplicated and deleted lines,
//! huge/NaN/negative numbers), never panic [`super::file::load_campaign`]; an error
//! names the file with a line and column inside the text; an accepted campaign has
//! every grid point's script parsed, the grid's size and checked thresholds.
//!
//! `PROPTEST_CASES` overrides the case count.

use proptest::prelude::*;

use super::file::load_campaign;

use test_support::mutate::{self, cases, location, location_in_text, mutations, no_panic, rig_dbc};

/// The shipped campaigns but the paper's 1310-point one (the same shape as c1_delay;
/// parsing its scripts in every case would make the property slow).
const SEEDS: [(&str, &str); 3] = [
    (
        "c1_delay.toml",
        include_str!("../../../deploy/campaigns/c1_delay.toml"),
    ),
    (
        "yrs_yaw_offset.toml",
        include_str!("../../../deploy/campaigns/yrs_yaw_offset.toml"),
    ),
    (
        "yrs_counter_freeze.toml",
        include_str!("../../../deploy/campaigns/yrs_counter_freeze.toml"),
    ),
];

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(256),
        // Failures print their minimal input; no regression files in the tree.
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_campaigns_load_or_are_refused_with_a_location(
        which in 0..SEEDS.len(),
        edits in mutations(),
    ) {
        let (file, seed) = SEEDS[which];
        let text = mutate::apply(seed, &edits);
        let result = no_panic(|| load_campaign(&text, file, rig_dbc()))
            .map_err(|p| TestCaseError::fail(format!("panicked: {p}\n--- input ---\n{text}")))?;
        match result {
            Ok(c) => {
                let points: usize = c.axes.iter().map(|a| a.len()).product();
                prop_assert!(points >= 1);
                prop_assert_eq!(c.faults.len(), points);
                prop_assert!(c.axes.len() == 2 || c.axes.len() == 3, "{}", c.axes.len());
                prop_assert!(!c.period.is_zero());
                for t in c.thresholds {
                    prop_assert!(t.warning_pct.is_finite() && t.error_pct.is_finite());
                    prop_assert!(0.0 <= t.warning_pct && t.warning_pct <= t.error_pct, "{t:?}");
                }
                for (_, script) in &c.faults {
                    prop_assert!(!script.faults.is_empty());
                    prop_assert_eq!(script.seed, c.seed);
                }
            }
            Err(e) => {
                let message = e.to_string();
                let Some(at) = location(&message, file) else {
                    return Err(TestCaseError::fail(format!(
                        "error without file:line:column: {message:?}\n--- input ---\n{text}"
                    )));
                };
                prop_assert!(
                    location_in_text(&text, at),
                    "location {:?} outside the text: {:?}\n--- input ---\n{}", at, message, text
                );
            }
        }
    }
}
