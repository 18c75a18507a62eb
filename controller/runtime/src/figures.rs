//! Figures the collector computes from the tick records as they stream past, so that a long run
//! keeps no rows in memory: latency percentiles of a histogram, and the contact figures of a
//! soft-contact run (peak force, impact velocity, settling time). The summary reports them.

use crate::types::TraceRow;
use hdrhistogram::Histogram;
use msgs::MAX_STATES;
use serde::{Deserialize, Serialize};

/// Percentiles of a latency histogram, in microseconds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LatencyUs {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl LatencyUs {
    pub fn from_histogram(h: &Histogram<u64>) -> Option<Self> {
        if h.is_empty() {
            return None;
        }
        let us = |ns: u64| ns as f64 / 1_000.0;
        Some(Self {
            count: h.len(),
            p50: us(h.value_at_quantile(0.50)),
            p90: us(h.value_at_quantile(0.90)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
        })
    }
}

/// Band of the settling time: within 5 % of the preload.
pub const SETTLING_BAND: f64 = 0.05;

/// The contact figures of a run, from its trace rows (at the controller's period: a contact
/// transient shorter than a period, such as the stiff barrier's impact, is only sampled).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ContactFigures {
    /// Largest contact force over the samples (N).
    pub peak_force_n: f64,
    /// Contact force at the last sample (N).
    pub final_force_n: f64,
    /// Plant time of the first sample with a contact force (s); `null`: never in contact.
    pub first_contact_s: Option<f64>,
    /// The contacting body's velocity at the first contact, from the true state: at the last
    /// sample before the first one in contact (the approach speed; the sample in contact has
    /// already been braked by the barrier); `null` without a true state or a contact.
    pub impact_velocity_mps: Option<f64>,
    /// From the first contact to the sample after which the contact force stays within 5 % of
    /// the preload to the end of the trace (s); `null` if it never does, or without a preload.
    pub settling_time_s: Option<f64>,
    /// The preload the scenario holds (N), where it has one.
    pub preload_n: Option<f64>,
}

/// Where the contacting body is in the true state, and the barrier (the linear motor: `x2`,
/// `x2'`, `d`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactGeometry {
    pub position_state: usize,
    pub velocity_state: usize,
    pub barrier_m: f64,
}

/// What the contact figures need to know of the scenario: the preload it holds and where the
/// contacting body is in the true state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactSpec {
    pub preload_n: Option<f64>,
    pub geometry: Option<ContactGeometry>,
}

/// The contact figures computed row by row (the collector takes every tick's row in, recorded
/// or not, and keeps no rows): the same figures as [`ContactFigures::from_rows`] over the same
/// rows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ContactTracker {
    spec: ContactSpec,
    seen: bool,
    peak_force_n: f64,
    final_force_n: Option<f64>,
    first_contact_s: Option<f64>,
    impact_velocity_mps: Option<f64>,
    prev_true_x: Option<[f64; MAX_STATES]>,
    /// Some force row was outside the settling band; the last one was.
    any_outside: bool,
    last_outside: bool,
    /// Time of the first force row inside the band after the last one outside.
    back_in_band_s: Option<f64>,
}

impl ContactTracker {
    pub fn new(spec: ContactSpec) -> Self {
        Self {
            spec,
            ..Self::default()
        }
    }

    /// Take one row in. No allocation.
    pub fn add(&mut self, r: &TraceRow) {
        let t = r.plant_time_ns as f64 * 1e-9;
        let beyond = match (self.spec.geometry, r.true_x) {
            (Some(g), Some(x)) => x[g.position_state] > g.barrier_m,
            _ => false,
        };
        if self.first_contact_s.is_none() && (r.contact_force_n.is_some_and(|f| f > 0.0) || beyond)
        {
            self.first_contact_s = Some(t);
            if let Some(g) = self.spec.geometry {
                // The sample before the first in contact (the first row's own, if it is that).
                let x = if self.seen {
                    self.prev_true_x
                } else {
                    r.true_x
                };
                self.impact_velocity_mps = x.map(|x| x[g.velocity_state]);
            }
        }
        if let Some(f) = r.contact_force_n {
            self.peak_force_n = self.peak_force_n.max(f);
            self.final_force_n = Some(f);
            if let Some(p) = self.spec.preload_n {
                if (f - p).abs() > SETTLING_BAND * p.abs() {
                    self.any_outside = true;
                    self.last_outside = true;
                } else if self.last_outside {
                    self.last_outside = false;
                    self.back_in_band_s = Some(t);
                }
            }
        }
        self.prev_true_x = r.true_x;
        self.seen = true;
    }

    /// `None` when no row carried a contact force.
    pub fn figures(&self) -> Option<ContactFigures> {
        let final_force_n = self.final_force_n?;
        let settling_time_s = match (self.first_contact_s, self.spec.preload_n) {
            (Some(t0), Some(_)) => {
                if !self.any_outside {
                    // Never outside after contact (nor before): settled at the first contact.
                    Some(0.0)
                } else if self.last_outside {
                    None
                } else {
                    self.back_in_band_s.map(|t| (t - t0).max(0.0))
                }
            }
            _ => None,
        };
        Some(ContactFigures {
            peak_force_n: self.peak_force_n,
            final_force_n,
            first_contact_s: self.first_contact_s,
            impact_velocity_mps: self.impact_velocity_mps,
            settling_time_s,
            preload_n: self.spec.preload_n,
        })
    }
}

impl ContactFigures {
    /// The figures of `rows` ([`ContactTracker`] over them). `None` when no row carries a
    /// contact force. The first contact is the first sample with a contact force or (with
    /// `geometry` and a true state) beyond the barrier: a sample taken while the body rebounds
    /// from its first impact is beyond the barrier with no force.
    pub fn from_rows(
        rows: &[TraceRow],
        preload_n: Option<f64>,
        geometry: Option<ContactGeometry>,
    ) -> Option<Self> {
        let mut t = ContactTracker::new(ContactSpec {
            preload_n,
            geometry,
        });
        rows.iter().for_each(|r| t.add(r));
        t.figures()
    }
}
