//! The progress line of `trajopt` and `bangbang` on a terminal: a thread reads the search's
//! [`Meter`] ten times a second and draws iteration, final time, infeasibility and elapsed
//! time on stderr with `indicatif`; the line is cleared when the search ends. Off a terminal
//! nothing is drawn and the search gets no meter. Standard output is never touched.

use design::timeopt::progress::Meter;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Run `search` with a meter drawn on stderr when stderr is a terminal (module text); `what`
/// names the command on the line.
pub fn with_progress<T>(what: &str, search: impl FnOnce(Option<&'static Meter>) -> T) -> T {
    if !std::io::stderr().is_terminal() {
        return search(None);
    }
    // One meter per command: the process draws one search.
    let meter: &'static Meter = Box::leak(Box::new(Meter::new()));
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        let drawer = s.spawn(|| draw(what, meter, &done));
        let out = search(Some(meter));
        done.store(true, Ordering::Release);
        drawer.thread().unpark();
        // A drawing thread that panicked loses only the line.
        let _ = drawer.join();
        out
    })
}

fn draw(what: &str, meter: &Meter, done: &AtomicBool) {
    let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("{spinner} {prefix}: {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_spinner());
    bar.set_style(style);
    bar.set_prefix(what.to_string());
    bar.set_message("starting");
    while !done.load(Ordering::Acquire) {
        std::thread::park_timeout(Duration::from_millis(100));
        bar.set_message(line(meter));
        bar.tick();
    }
    bar.finish_and_clear();
}

/// The line's message for the meter's last reading.
fn line(meter: &Meter) -> String {
    let r = meter.read();
    if r.iterations == 0 {
        return "starting".into();
    }
    format!(
        "iteration {}, t_f {:.6} s, infeasibility {:.1e}",
        r.iterations, r.t_final_s, r.violation
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_names_iteration_final_time_and_infeasibility() {
        let m = Meter::new();
        assert_eq!(line(&m), "starting");
        m.iteration(1.0850412, 3.2e-10);
        assert_eq!(
            line(&m),
            "iteration 1, t_f 1.085041 s, infeasibility 3.2e-10"
        );
    }

    #[test]
    fn off_a_terminal_the_search_gets_no_meter() {
        // `cargo test` captures stderr into a pipe or file, never a terminal here; when it is
        // one, the search runs with a meter, which is what the function is for.
        let terminal = std::io::stderr().is_terminal();
        assert_eq!(with_progress("test", |m| m.is_some()), terminal);
    }
}
