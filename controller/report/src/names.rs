//! The names and units of each model's states and inputs (axis labels, the summary's rows,
//! the feed's and the export's field names).

/// Names and units of a model's states and inputs, for axis labels.
pub fn axis_names(model: &str, nx: usize, nu: usize) -> (Vec<(String, String)>, Vec<String>) {
    let pair = |a: [&str; 4], unit: [&str; 4]| -> Vec<(String, String)> {
        a.iter()
            .zip(unit)
            .map(|(n, u)| (n.to_string(), u.to_string()))
            .collect()
    };
    let (states, inputs): (Vec<(String, String)>, Vec<String>) = match model {
        "ibm7535" | "ibm7535-friction" | "arm-vertical" => (
            pair(["q1", "q2", "q1'", "q2'"], ["rad", "rad", "rad/s", "rad/s"]),
            vec!["tau1 (N m)".into(), "tau2 (N m)".into()],
        ),
        "xy-table" => (
            pair(["X", "Y", "X'", "Y'"], ["m", "m", "m/s", "m/s"]),
            vec!["u_X (A)".into(), "u_Y (A)".into()],
        ),
        "linear-motor" => (
            pair(["x1", "x2", "x1'", "x2'"], ["m", "m", "m/s", "m/s"]),
            vec!["v_a (V)".into()],
        ),
        _ => (Vec::new(), Vec::new()),
    };
    let states = (0..nx)
        .map(|i| {
            states
                .get(i)
                .cloned()
                .unwrap_or_else(|| (format!("x{}", i + 1), String::new()))
        })
        .collect();
    let inputs = (0..nu)
        .map(|i| {
            inputs
                .get(i)
                .cloned()
                .unwrap_or_else(|| format!("u{}", i + 1))
        })
        .collect();
    (states, inputs)
}

/// `X 1.20e-5 m, Y 3.00e-6 m, ...`: each state's value, written by `fmt`, with its name and
/// unit (`states` as [`axis_names`] gives them).
pub(crate) fn labelled_states(
    values: &[f64],
    states: &[(String, String)],
    fmt: impl Fn(f64) -> String,
) -> String {
    values
        .iter()
        .zip(states)
        .map(|(v, (name, unit))| format!("{name} {} {unit}", fmt(*v)).trim_end().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// `u_X 3.52 A, u_Y 2.10 A`: each input's value, written by `fmt`, with its name and unit
/// (`inputs` as [`axis_names`] gives them, `"u_X (A)"`).
pub(crate) fn labelled_inputs(
    values: &[f64],
    inputs: &[String],
    fmt: impl Fn(f64) -> String,
) -> String {
    values
        .iter()
        .zip(inputs)
        .map(|(v, label)| match label.split_once(" (") {
            Some((name, unit)) => format!("{name} {} {}", fmt(*v), unit.trim_end_matches(')')),
            None => format!("{label} {}", fmt(*v)),
        })
        .collect::<Vec<_>>()
        .join(", ")
}
