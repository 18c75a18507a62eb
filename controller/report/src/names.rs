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
