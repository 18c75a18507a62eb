//! Progress of the long commands on a terminal (`indicatif`): a bar with the elapsed time and
//! an estimate of the remaining one, on stderr, cleared when the work ends. Off a terminal
//! nothing is drawn (logs and pipes get no control characters); standard output is never
//! touched.
//!
//! Two kinds: [`Progress::steps`] counts units of work as they complete (the periods of a
//! design, Monte Carlo realizations); [`Progress::timed`] follows a run whose length is known
//! in advance (`soak`, `jitter-test`), its position the time elapsed, redrawn by a thread of its
//! own a few times a second.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A progress bar, or nothing off a terminal. Cleared when dropped.
pub struct Progress {
    bar: Option<ProgressBar>,
    /// The timed kind's redrawing thread: told to stop, then joined, on drop.
    timer: Option<(Arc<AtomicBool>, std::thread::JoinHandle<()>)>,
}

/// stderr when it is a terminal.
fn terminal() -> Option<ProgressDrawTarget> {
    std::io::stderr()
        .is_terminal()
        .then(ProgressDrawTarget::stderr)
}

impl Progress {
    /// A bar of `len` units of work called `unit` (`"periods"`), named `what`.
    pub fn steps(what: &str, len: u64, unit: &str) -> Self {
        Self::steps_to(terminal(), what, len, unit)
    }

    /// [`Self::steps`] drawn on `target` (`None`: nothing).
    pub fn steps_to(target: Option<ProgressDrawTarget>, what: &str, len: u64, unit: &str) -> Self {
        let bar = target.map(|t| {
            let bar = ProgressBar::with_draw_target(Some(len), t);
            bar.set_style(
                ProgressStyle::with_template(&format!(
                    "{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {unit}, {{elapsed}} (about {{eta}} left){{msg}}"
                ))
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.set_prefix(what.to_string());
            bar
        });
        Self { bar, timer: None }
    }

    /// A bar over `total` of wall time from now, named `what`; [`Self::message`] says what it is
    /// doing.
    pub fn timed(what: &str, total: Duration) -> Self {
        Self::timed_to(terminal(), what, total)
    }

    /// [`Self::timed`] drawn on `target` (`None`: nothing).
    pub fn timed_to(target: Option<ProgressDrawTarget>, what: &str, total: Duration) -> Self {
        let Some(t) = target else {
            return Self {
                bar: None,
                timer: None,
            };
        };
        let total_s = total.as_secs().max(1);
        let bar = ProgressBar::with_draw_target(Some(total_s), t);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {elapsed} of about {len}s (about {eta} left){msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(what.to_string());
        let done = Arc::new(AtomicBool::new(false));
        let (b, d) = (bar.clone(), done.clone());
        let started = Instant::now();
        let timer = std::thread::Builder::new()
            .name("progress".into())
            .spawn(move || {
                while !d.load(Ordering::Acquire) {
                    b.set_position(started.elapsed().as_secs().min(total_s));
                    std::thread::park_timeout(Duration::from_millis(250));
                }
            })
            .ok()
            .map(|h| (done, h));
        Self {
            bar: Some(bar),
            timer,
        }
    }

    /// `n` units done.
    pub fn set(&self, n: u64) {
        if let Some(b) = &self.bar {
            b.set_position(n);
        }
    }

    /// What is being done now, after the figures (`", cyclictest"`).
    pub fn message(&self, msg: impl Into<String>) {
        if let Some(b) = &self.bar {
            let msg = msg.into();
            b.set_message(if msg.is_empty() {
                msg
            } else {
                format!(": {msg}")
            });
        }
    }

    /// Clear the bar now (the work is done; what follows is printed on a clean line).
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }

    /// Whether anything is drawn.
    pub fn is_drawn(&self) -> bool {
        self.bar.is_some()
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some((done, handle)) = self.timer.take() {
            done.store(true, Ordering::Release);
            handle.thread().unpark();
            let _ = handle.join();
        }
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use indicatif::InMemoryTerm;

    fn term() -> (InMemoryTerm, Option<ProgressDrawTarget>) {
        let t = InMemoryTerm::new(4, 120);
        let target = ProgressDrawTarget::term_like(Box::new(t.clone()));
        (t, Some(target))
    }

    #[test]
    fn a_steps_bar_shows_the_count_its_unit_and_the_remaining_time() {
        let (t, target) = term();
        let p = Progress::steps_to(target, "design", 3, "periods");
        assert!(p.is_drawn());
        p.set(2);
        p.message("100 ms");
        if let Some(b) = &p.bar {
            b.tick();
        }
        let screen = t.contents();
        assert!(
            screen.starts_with("design [===================="),
            "{screen}"
        );
        for needle in ["2/3 periods", "left): 100 ms"] {
            assert!(screen.contains(needle), "{needle:?} not in {screen:?}");
        }
        drop(p);
        assert_eq!(t.contents().trim(), "", "cleared at the end");
    }

    #[test]
    fn off_a_terminal_nothing_is_drawn_and_nothing_fails() {
        let p = Progress::steps_to(None, "design", 3, "periods");
        assert!(!p.is_drawn());
        p.set(1);
        p.message("x");
        let t = Progress::timed_to(None, "soak", Duration::from_secs(10));
        assert!(!t.is_drawn() && t.timer.is_none());
    }

    #[test]
    fn a_timed_bar_follows_the_clock_until_dropped() {
        let (t, target) = term();
        let p = Progress::timed_to(target, "soak", Duration::from_secs(60));
        p.message("12 motions");
        if let Some(b) = &p.bar {
            b.tick();
        }
        let screen = t.contents();
        assert!(
            screen.starts_with("soak [")
                && screen.contains("of about 60s")
                && screen.contains(": 12 motions"),
            "{screen:?}"
        );
        drop(p);
        assert_eq!(t.contents().trim(), "");
    }
}
