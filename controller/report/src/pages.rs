//! The report commands: `controller report RUN_DIR` and `controller compare RUN_A RUN_B`.
//!
//! A report reads a run directory ([`crate::run`]) and writes PNG figures
//! ([`crate::figures`]) and a static `report.html` (no script, no network, relative image links)
//! into `RUN_DIR/report/`; a comparison draws both runs into the same figures, with
//! `compare.html`.

use crate::figures::figures;
use crate::html::{html_page, write_html};
use crate::run::{
    COMPARE_HTML, REPORT_DIR, REPORT_HTML, ReportError, ReportIndex, invalid, load_run,
};
use std::path::Path;

/// `controller report RUN_DIR`: the figures and `report.html` in `RUN_DIR/report/`.
pub fn report(run_dir: &Path) -> Result<ReportIndex, ReportError> {
    let run = load_run(run_dir)?;
    let out = run_dir.join(REPORT_DIR);
    let figs = figures(std::slice::from_ref(&run), &out)?;
    let html = out.join(REPORT_HTML);
    let title = format!(
        "Run {} ({}, {})",
        if run.summary.instance.is_empty() {
            &run.label
        } else {
            &run.summary.instance
        },
        run.model,
        run.summary.outcome.as_str()
    );
    write_html(&html, &html_page(&title, std::slice::from_ref(&run), &figs))?;
    Ok(ReportIndex {
        dir: out,
        html,
        figures: figs,
    })
}

/// `controller compare RUN_A RUN_B --out DIR`: both runs in the same figures, and
/// `compare.html`.
pub fn compare(run_a: &Path, run_b: &Path, out: &Path) -> Result<ReportIndex, ReportError> {
    let mut a = load_run(run_a)?;
    let mut b = load_run(run_b)?;
    a.tag = "A".into();
    b.tag = "B".into();
    if let (Some(ta), Some(tb)) = (&a.trace, &b.trace)
        && (ta.nx, ta.nu) != (tb.nx, tb.nu)
    {
        return Err(invalid(
            run_b,
            format!(
                "{} states and {} inputs; {} has {} and {}",
                tb.nx,
                tb.nu,
                run_a.display(),
                ta.nx,
                ta.nu
            ),
        ));
    }
    let runs = [a, b];
    let figs = figures(&runs, out)?;
    let html = out.join(COMPARE_HTML);
    let title = format!("A {} against B {}", runs[0].label, runs[1].label);
    write_html(&html, &html_page(&title, &runs, &figs))?;
    Ok(ReportIndex {
        dir: out.to_owned(),
        html,
        figures: figs,
    })
}
