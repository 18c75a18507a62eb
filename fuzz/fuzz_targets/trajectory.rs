//! The trajectory-file reader on arbitrary text: `parse_csv` refuses naming the file and line,
//! or returns a trajectory that validates, interpolates and writes back to itself.

#![no_main]

use design::trajectory::{Expect, Trajectory};
use libfuzzer_sys::fuzz_target;
use plant_model::config::Preset;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new("fuzz/ref.csv");
    let loose = |n_states, n_inputs| Expect {
        n_states,
        n_inputs,
        ..Expect::default()
    };
    let expects = [
        Expect::for_preset(Preset::XyTable, None),
        Expect::for_preset(Preset::Ibm7535, None),
        Expect::for_preset(Preset::LinearMotor, None),
        loose(4, 2),
        loose(3, 1),
        loose(1, 1),
    ];
    for expect in &expects {
        match Trajectory::parse_csv(path, text, expect) {
            Err(e) => {
                let e = e.to_string();
                assert!(
                    e.starts_with("fuzz/ref.csv: line "),
                    "no file/line in {e:?}"
                );
            }
            Ok(tr) => {
                tr.validate().expect("a parsed trajectory validates");
                assert_eq!(tr.n_states(), expect.n_states);
                assert_eq!(tr.n_inputs(), expect.n_inputs);
                let end = tr.duration_s();
                for t in [-1.0, 0.0, 0.5 * end, end, 2.0 * end] {
                    let x = tr.state_at(t);
                    assert_eq!(x.len(), expect.n_states);
                    assert!(x.iter().all(|v| v.is_finite()), "state_at({t}) = {x:?}");
                }
                let back = Trajectory::parse_csv(path, &tr.to_csv(), expect)
                    .expect("what was read writes back readable");
                assert_eq!(back, tr);
            }
        }
    }
});
