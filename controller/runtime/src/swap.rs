//! Requests to the running loop, and the period swap.
//!
//! The control plane and the loop share nothing but two wait-free SPSC rings ([`link`]): the
//! plane pushes [`LoopRequest`]s, the loop takes them at the start of a tick (before the law)
//! and pushes one [`LoopReply`] per request. Scripted swaps from the config
//! (`[[controller.swap]]`, at a motion time) take the same path inside the loop, so a lock-step
//! run, which has no wall-clock instant to aim a request at, swaps deterministically.
//!
//! # The swap
//! All tables of a scenario share the time origin `t0` (the instant of `k = 0`) and the final
//! time. A tick at motion time `t = t_k` on the old grid (`k T`, or an unequally sampled
//! table's instant) that sees a swap to the grid `t'_j` (`j T'`):
//! - if `t` is on the new grid (`t = t'_j` for some `j`), this tick already applies the new
//!   table, with `k' = j`;
//! - otherwise this tick applies the old table, and the next tick is the first instant of the
//!   new grid after it, `t'_j > t` (uniform: `t' = (floor(t / T') + 1) T'`), with `k' = j`: the
//!   old tick's input is held over `t'_j - t` (shorter than the new grid's interval there, and
//!   than the old one's or not) instead of `t_(k+1) - t_k`. The swap is applied before the
//!   driver waits for that tick ([`Swapper::apply_planned`]), so a late wake-up skips on the new
//!   grid. That hold is
//!   the cost of the swap: for that one interval the input was computed for a hold of `T`; the
//!   reference and the feed-forward continue in plant time without a jump.
//!
//! Outside a motion (armed, holding, disarmed) there is no grid to keep: the next tick applies
//! the new period at once. Never does a tick apply one period with another period's gains: the
//! schedule, its period, its table id and `k` change together between two ticks
//! ([`crate::tick::Ticker::swap`]), and every command carries them.

use crate::tick::Ticker;
use crate::types::{DaemonState, Phase, Refusal, StateRequest};

/// What the control plane asks of the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopRequestKind {
    State(StateRequest),
    /// Swap to the table of this period, ns.
    SetPeriod(u64),
    /// End the run (the daemon then exits and writes its run directory).
    Stop,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoopRequest {
    pub id: u64,
    pub kind: LoopRequestKind,
}

/// What the loop did with a request.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Accepted {
    pub state: DaemonState,
    /// The period applied after the request, s.
    pub period_s: f64,
    /// A swap: the motion time of the first tick on the new period (`null` outside a
    /// motion: the next tick).
    pub first_tick_motion_time_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopReply {
    pub id: u64,
    pub result: Result<Accepted, Refusal>,
}

/// Requests queued beyond this are refused by the plane as busy.
pub const LINK_CAPACITY: usize = 64;

/// The loop's ends of the rings.
pub struct LoopLink {
    pub requests: rtrb::Consumer<LoopRequest>,
    pub replies: rtrb::Producer<LoopReply>,
}

/// The control plane's ends.
pub struct PlaneLink {
    pub requests: rtrb::Producer<LoopRequest>,
    pub replies: rtrb::Consumer<LoopReply>,
}

/// Make both rings (set-up, before the first tick).
pub fn link() -> (LoopLink, PlaneLink) {
    let (req_tx, req_rx) = rtrb::RingBuffer::new(LINK_CAPACITY);
    let (rep_tx, rep_rx) = rtrb::RingBuffer::new(LINK_CAPACITY);
    (
        LoopLink {
            requests: req_rx,
            replies: rep_tx,
        },
        PlaneLink {
            requests: req_tx,
            replies: rep_rx,
        },
    )
}

/// A swap scripted in the config: at motion time `at_ns`, to `period_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScriptedSwap {
    pub at_ns: u64,
    pub period_ns: u64,
}

/// The next tick of a planned swap.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Planned {
    index: usize,
    k_new: u64,
    /// The hold of the last old tick, ns (shorter than its interval).
    hold_ns: u64,
    /// `hold_ns` over the old tick's interval.
    fraction: f64,
}

/// The loop's side of requests and swaps. Its buffers are made before the first tick; the
/// per-tick work is arithmetic and ring operations.
pub struct Swapper {
    script: Vec<ScriptedSwap>,
    next_script: usize,
    planned: Option<Planned>,
    /// Swaps applied.
    pub swaps: u64,
    /// A stop was requested.
    pub stop_requested: bool,
}

impl Swapper {
    pub fn new(mut script: Vec<ScriptedSwap>) -> Self {
        script.sort_by_key(|s| s.at_ns);
        Self {
            script,
            next_script: 0,
            planned: None,
            swaps: 0,
            stop_requested: false,
        }
    }

    /// Before the tick at nominal instant `t_tick_ns` (a deadline, or the sample's plant time
    /// in lock-step): apply a swap planned for this tick, take the requests, plan or apply a
    /// swap. Returns the interval to the next tick, ns.
    pub fn before_tick<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        link: Option<&mut LoopLink>,
    ) -> u64 {
        self.apply_planned(ticker);
        let mut pending: Option<(usize, Option<u64>)> = None;
        // Scripted swaps, at a motion time (only while the motion runs).
        if ticker.phase() == Phase::Run
            && let Some(s) = self.script.get(self.next_script)
            && ticker.motion_time_ns() >= s.at_ns
        {
            self.next_script += 1;
            if let Some(i) = ticker.schedule_index(s.period_ns)
                && s.period_ns != ticker.schedule().period_ns()
            {
                pending = Some((i, None));
            }
        }
        if let Some(link) = link {
            while let Ok(r) = link.requests.pop() {
                let result = match r.kind {
                    LoopRequestKind::Stop => {
                        self.stop_requested = true;
                        Ok(self.accepted(ticker, None))
                    }
                    LoopRequestKind::State(s) => {
                        ticker.request(s).map(|_| self.accepted(ticker, None))
                    }
                    LoopRequestKind::SetPeriod(p) => match ticker.schedule_index(p) {
                        None => Err(Refusal::NoSuchPeriod),
                        Some(_) if self.planned.is_some() || pending.is_some() => {
                            Err(Refusal::SwapPending)
                        }
                        Some(i) => {
                            pending = Some((i, Some(r.id)));
                            continue;
                        }
                    },
                };
                // The plane sized the ring for its requests: a full reply ring loses a reply
                // (the plane times out on it), never blocks the loop.
                let _ = link.replies.push(LoopReply { id: r.id, result });
            }
            if let Some((index, Some(id))) = pending {
                let first = self.plan(ticker, index);
                let _ = link.replies.push(LoopReply {
                    id,
                    result: Ok(Accepted {
                        period_s: ticker.period_of(index) as f64 / 1e9,
                        ..self.accepted(ticker, first)
                    }),
                });
                return self.interval(ticker);
            }
        }
        if let Some((index, _)) = pending {
            self.plan(ticker, index);
        }
        self.interval(ticker)
    }

    /// Apply the swap planned for the coming tick, if any. The driver calls this before it
    /// waits for that tick, so that the wait (the real-time skip of a late wake-up, the sample
    /// wait) already sees the new schedule and its `k`; [`Self::before_tick`] calls it too.
    pub fn apply_planned<const NX: usize, const NU: usize>(&mut self, ticker: &mut Ticker<NX, NU>) {
        if let Some(p) = self.planned.take() {
            ticker.swap(p.index, p.k_new, p.fraction);
            self.swaps += 1;
        }
    }

    fn accepted<const NX: usize, const NU: usize>(
        &self,
        ticker: &Ticker<NX, NU>,
        first_tick_ns: Option<u64>,
    ) -> Accepted {
        Accepted {
            state: ticker.state(),
            period_s: ticker.schedule().period_ns() as f64 / 1e9,
            first_tick_motion_time_s: first_tick_ns.map(|t| t as f64 / 1e9),
        }
    }

    /// Plan (or apply) the swap to schedule `index`; the motion time of the first new tick.
    fn plan<const NX: usize, const NU: usize>(
        &mut self,
        ticker: &mut Ticker<NX, NU>,
        index: usize,
    ) -> Option<u64> {
        if ticker.phase() != Phase::Run {
            ticker.swap(index, ticker.k(), 1.0);
            self.swaps += 1;
            return None;
        }
        let t_motion = ticker.motion_time_ns();
        let new = ticker.schedule_at(index);
        let j = new.index_at_or_after(t_motion);
        let t_first = new.time_ns(j);
        if t_first == t_motion {
            ticker.swap(index, j, 1.0);
            self.swaps += 1;
            return Some(t_motion);
        }
        let hold_ns = t_first - t_motion;
        self.planned = Some(Planned {
            index,
            k_new: j,
            hold_ns,
            fraction: hold_ns as f64 / ticker.next_interval_ns() as f64,
        });
        Some(t_first)
    }

    /// The interval from this tick to the next, ns: the planned swap's hold, or the schedule's.
    fn interval<const NX: usize, const NU: usize>(&self, ticker: &Ticker<NX, NU>) -> u64 {
        match self.planned {
            Some(p) => p.hold_ns,
            None => ticker.next_interval_ns(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{Schedule, ScheduleEntry};
    use msgs::{MAX_OUTPUTS, PlantSample};
    use nalgebra::{Matrix1x2, Vector1, Vector2};

    /// A ramp reference on every period: x_ref(t) = (t, 1), sharing the final time 1.2 s.
    fn schedule(period_ms: u64) -> Schedule<2, 1> {
        let n = 1200 / period_ms;
        let entries = (0..=n)
            .map(|k| ScheduleEntry {
                gain: Matrix1x2::new(period_ms as f64, 0.0),
                gain_u: nalgebra::SMatrix::zeros(),
                u_ff: Vector1::new(0.0),
                x_ref: Vector2::new((k * period_ms) as f64 * 1e-3, 1.0),
            })
            .collect();
        Schedule::new(period_ms * 1_000_000, entries, Vector1::zeros()).unwrap()
    }

    fn ticker(first_ms: u64, others: &[u64]) -> Ticker<2, 1> {
        Ticker::new(schedule(first_ms), Vector1::new(1e9), None, 1200 / first_ms)
            .with_other_periods(others.iter().map(|&p| schedule(p)).collect())
    }

    fn sample(seq: u64, t_ns: u64) -> PlantSample {
        let mut outputs = [0.0; MAX_OUTPUTS];
        outputs[0] = t_ns as f64 * 1e-9;
        outputs[1] = 1.0;
        PlantSample {
            seq,
            plant_time_ns: t_ns,
            outputs,
            n_outputs: 2,
            n_inputs: 1,
            ..Default::default()
        }
    }

    /// Drive like the lock-step loop: plant time advances by the interval returned.
    fn run(
        t: &mut Ticker<2, 1>,
        s: &mut Swapper,
        link: &mut Option<LoopLink>,
    ) -> Vec<(u64, u64, u64, f64)> {
        let mut out = Vec::new();
        let mut plant_ns = 0;
        let mut seq = 0;
        while !t.is_finished() {
            let interval = s.before_tick(t, link.as_mut());
            let cmd = t.tick(&sample(seq, plant_ns), 0);
            out.push((plant_ns, cmd.period_ns, cmd.k, t.last_record().row.x_ref[0]));
            plant_ns += interval;
            seq += 1;
        }
        out
    }

    #[test]
    fn scripted_swaps_keep_every_tick_on_its_own_grid() {
        let mut t = ticker(100, &[60, 200]);
        let mut s = Swapper::new(vec![
            ScriptedSwap {
                at_ns: 300_000_000,
                period_ns: 60_000_000,
            },
            ScriptedSwap {
                at_ns: 700_000_000,
                period_ns: 200_000_000,
            },
        ]);
        let ticks = run(&mut t, &mut s, &mut None);
        assert_eq!(s.swaps, 2);
        for (plant_ns, period_ns, k, x_ref) in &ticks {
            // Every tick at its own grid's instant, with that grid's reference.
            assert_eq!(*plant_ns, k * period_ns, "{ticks:?}");
            assert!((x_ref - *plant_ns as f64 * 1e-9).abs() < 1e-12);
        }
        let periods: Vec<u64> = ticks.iter().map(|t| t.1 / 1_000_000).collect();
        // 100 ms up to 0.3 s (the swap tick at 0.3 s is on the 60 ms grid: swapped at once),
        // 60 ms up to 0.72 s (0.7 is not on the 200 ms grid: held to 0.8 s), then 200 ms.
        let times: Vec<u64> = ticks.iter().map(|t| t.0 / 1_000_000).collect();
        assert_eq!(&times[..4], &[0, 100, 200, 300]);
        assert_eq!(&periods[..4], &[100, 100, 100, 60]);
        let i = times.iter().position(|&t| t == 720).unwrap();
        assert_eq!((periods[i], times[i + 1], periods[i + 1]), (60, 800, 200));
        assert_eq!(*times.last().unwrap(), 1200);
    }

    /// The ramp on an unequally sampled grid keyed 100 ms: 20 ms up to 0.2 s, then 100 ms up
    /// to 1.2 s (N = 20).
    fn unequal(key_ns: u64) -> Schedule<2, 1> {
        let mut times: Vec<u64> = (0..=10).map(|k| k * 20_000_000).collect();
        times.extend((1..=10).map(|k| 200_000_000 + k * 100_000_000));
        let entries = times
            .iter()
            .map(|&t| ScheduleEntry {
                gain: Matrix1x2::new(7.0, 0.0),
                gain_u: nalgebra::SMatrix::zeros(),
                u_ff: Vector1::new(0.0),
                x_ref: Vector2::new(t as f64 * 1e-9, 1.0),
            })
            .collect();
        Schedule::new(key_ns, entries, Vector1::zeros())
            .unwrap()
            .with_instants(times)
            .unwrap()
    }

    #[test]
    fn an_unequally_sampled_schedule_ticks_on_its_instants_and_swaps_like_a_period() {
        // Alone: every tick at t_k, the interval to the next t_(k+1) - t_k.
        let mut t = Ticker::new(unequal(100_000_000), Vector1::new(1e9), None, 20);
        let ticks = run(&mut t, &mut Swapper::new(vec![]), &mut None);
        let times: Vec<u64> = ticks.iter().map(|t| t.0 / 1_000_000).collect();
        assert_eq!(
            &times[..13],
            &[0, 20, 40, 60, 80, 100, 120, 140, 160, 180, 200, 300, 400]
        );
        assert_eq!(*times.last().unwrap(), 1200);
        assert_eq!(ticks.len(), 21);
        for (plant_ns, _, _, x_ref) in &ticks {
            assert!((x_ref - *plant_ns as f64 * 1e-9).abs() < 1e-12);
        }
        // Swapped in from 60 ms at 0.3 s (on its grid: at once, k = 11) and out to 60 ms at
        // 0.5 s (0.5 is not on the 60 ms grid: held to 0.54 s); then from a fine instant.
        let mut t = Ticker::new(schedule(60), Vector1::new(1e9), None, 20)
            .with_other_periods(vec![unequal(100_000_000)]);
        let mut s = Swapper::new(vec![
            ScriptedSwap {
                at_ns: 300_000_000,
                period_ns: 100_000_000,
            },
            ScriptedSwap {
                at_ns: 500_000_000,
                period_ns: 60_000_000,
            },
        ]);
        let ticks = run(&mut t, &mut s, &mut None);
        assert_eq!(s.swaps, 2);
        let on_own_grid = |t: &Ticker<2, 1>, period_ns: u64, k: u64| {
            t.schedule_at(t.schedule_index(period_ns).unwrap())
                .time_ns(k)
        };
        for (plant_ns, period_ns, k, x_ref) in &ticks {
            assert_eq!(*plant_ns, on_own_grid(&t, *period_ns, *k), "{ticks:?}");
            assert!((x_ref - *plant_ns as f64 * 1e-9).abs() < 1e-12);
        }
        let seq: Vec<(u64, u64)> = ticks
            .iter()
            .map(|t| (t.0 / 1_000_000, t.1 / 1_000_000))
            .collect();
        let i = seq.iter().position(|&(t, _)| t == 300).unwrap();
        assert_eq!(
            &seq[i..i + 4],
            &[(300, 100), (400, 100), (500, 100), (540, 60)]
        );
        assert_eq!(seq.last(), Some(&(1200, 60)));

        // From 100 ms uniform into the fine part: at 0.1 s (on it, k = 5), then 20 ms ticks.
        let mut t = Ticker::new(schedule(100), Vector1::new(1e9), None, 12);
        // (Keyed 50 ms: another key than the uniform 100 ms.)
        t = t.with_other_periods(vec![unequal(50_000_000)]);
        let mut s = Swapper::new(vec![ScriptedSwap {
            at_ns: 100_000_000,
            period_ns: 50_000_000,
        }]);
        let ticks = run(&mut t, &mut s, &mut None);
        let seq: Vec<(u64, u64)> = ticks.iter().map(|t| (t.0 / 1_000_000, t.2)).collect();
        assert_eq!(&seq[..4], &[(0, 0), (100, 5), (120, 6), (140, 7)]);
        assert_eq!(seq.last(), Some(&(1200, 20)));
    }

    #[test]
    fn requests_are_answered_and_unknown_periods_refused() {
        let mut t = ticker(100, &[60]);
        let mut s = Swapper::new(vec![]);
        let (loop_end, mut plane) = link();
        let mut l = Some(loop_end);
        let push = |plane: &mut PlaneLink, id, kind| {
            plane.requests.push(LoopRequest { id, kind }).unwrap()
        };
        push(&mut plane, 1, LoopRequestKind::SetPeriod(70_000_000));
        push(&mut plane, 2, LoopRequestKind::State(StateRequest::Start));
        s.before_tick(&mut t, l.as_mut());
        let r1 = plane.replies.pop().unwrap();
        assert_eq!((r1.id, r1.result), (1, Err(Refusal::NoSuchPeriod)));
        let r2 = plane.replies.pop().unwrap();
        assert_eq!(
            (r2.id, r2.result.unwrap_err()),
            (2, Refusal::AlreadyRunning)
        );
        t.tick(&sample(0, 0), 0);
        // At k = 1 (0.1 s): 60 ms grid's next instant is 0.12 s.
        push(&mut plane, 3, LoopRequestKind::SetPeriod(60_000_000));
        push(&mut plane, 4, LoopRequestKind::SetPeriod(100_000_000));
        let dt = s.before_tick(&mut t, l.as_mut());
        assert_eq!(dt, 20_000_000);
        let r4 = plane.replies.pop().unwrap();
        assert_eq!((r4.id, r4.result), (4, Err(Refusal::SwapPending)));
        let r3 = plane.replies.pop().unwrap();
        let a = r3.result.unwrap();
        assert_eq!(r3.id, 3);
        assert_eq!(a.first_tick_motion_time_s, Some(0.12));
        assert_eq!(a.period_s, 0.06);
        let c = t.tick(&sample(1, 100_000_000), 0);
        assert_eq!((c.period_ns, c.k), (100_000_000, 1));
        s.before_tick(&mut t, l.as_mut());
        let c = t.tick(&sample(2, 120_000_000), 0);
        assert_eq!((c.period_ns, c.k), (60_000_000, 2));
        assert_eq!(t.k_final(), 20);
        push(&mut plane, 5, LoopRequestKind::Stop);
        s.before_tick(&mut t, l.as_mut());
        assert!(s.stop_requested);
        assert!(plane.replies.pop().unwrap().result.is_ok());
    }

    #[test]
    fn a_swap_off_the_grid_re_expresses_the_prediction_for_the_shorter_interval() {
        use crate::schedule::{Estimator, EstimatorEntry};
        use nalgebra::{Matrix2, Matrix2x1};
        // dx_hat' = dx_hat + 0.5 (y - x_ref): the prediction moves half-way to the measured
        // deviation each interval (a = I - h c with c = I, h = 0.5 I).
        let est = || Estimator {
            p: 2,
            entries: vec![EstimatorEntry {
                a: Matrix2::identity() * 0.5,
                h: Matrix2::identity() * 0.5,
                gamma: Matrix2x1::zeros(),
                gamma1: Matrix2x1::zeros(),
                c: Matrix2::identity(),
            }],
        };
        let mut t = Ticker::new(
            schedule(100).with_estimator(est()),
            Vector1::new(1e9),
            None,
            12,
        )
        .with_other_periods(vec![schedule(60).with_estimator(est())]);
        let mut s = Swapper::new(vec![ScriptedSwap {
            at_ns: 100_000_000,
            period_ns: 60_000_000,
        }]);
        // The measured position is 1 above the reference at every sample.
        let meas = |seq: u64, t_ns: u64| {
            let mut m = sample(seq, t_ns);
            m.outputs[0] += 1.0;
            m
        };
        assert_eq!(s.before_tick(&mut t, None), 100_000_000);
        t.tick(&meas(0, 0), 0);
        // At k = 1 (0.1 s): the 60 ms grid's next instant is 0.12 s, a fifth of the old interval.
        assert_eq!(s.before_tick(&mut t, None), 20_000_000);
        t.tick(&meas(1, 100_000_000), 0);
        // The estimate used at 0.1 s was 0.5; the prediction for 0.2 s is 0.5 a + 0.5 = 0.75.
        assert!((t.last_record().row.x[0] - (0.1 + 0.5)).abs() < 1e-12);
        s.before_tick(&mut t, None);
        t.tick(&meas(2, 120_000_000), 0);
        // For 0.12 s: 0.5 + (0.75 - 0.5) * 0.2 = 0.55, on the 60 ms table, k = 2.
        let row = t.last_record().row;
        assert_eq!((row.period_ns, row.k), (60_000_000, 2));
        assert!((row.x[0] - (0.12 + 0.55)).abs() < 1e-12, "{row:?}");
    }

    #[test]
    fn states_follow_requests() {
        let mut t = ticker(100, &[]).start_disarmed();
        assert_eq!(t.state(), DaemonState::Disarmed);
        let c = t.tick(&sample(0, 0), 0);
        assert_ne!(c.flags & msgs::command_flags::DISABLED, 0);
        assert_eq!(c.inputs[0], 0.0);
        assert_eq!(t.request(StateRequest::Start), Err(Refusal::NotArmed));
        assert_eq!(t.request(StateRequest::Arm), Ok(DaemonState::Armed));
        assert!(!t.at_start());
        t.tick(&sample(1, 0), 0);
        assert!(t.at_start(), "the default approach settles at once");
        assert_eq!(t.request(StateRequest::Start), Ok(DaemonState::Running));
        for seq in 2..5 {
            t.tick(&sample(seq, 0), 0);
        }
        assert_eq!(t.request(StateRequest::Hold), Ok(DaemonState::Holding));
        let k = t.k();
        let c = t.tick(&sample(5, 0), 0);
        assert_ne!(c.flags & msgs::command_flags::HOLD, 0);
        assert_eq!(t.k(), k, "holding stops the reference");
        // The held point: the position of x_ref[k], zero velocity.
        assert_eq!(t.last_record().row.x_ref[1], 0.0);
        assert_eq!(t.request(StateRequest::Start), Ok(DaemonState::Running));
        assert_eq!(t.request(StateRequest::Arm), Err(Refusal::AlreadyRunning));
        assert_eq!(t.request(StateRequest::Disarm), Ok(DaemonState::Disarmed));
    }
}
