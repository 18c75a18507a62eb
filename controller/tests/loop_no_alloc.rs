//! Both real-time loops of the pair, proved whole under the one counting allocator: the
//! controller's real-time loop (`runtime::rt::run_loop`, `Drive::Realtime`, its iceoryx2 ports)
//! against the real-time plant (`plant_sim::process::run`, the simulated X-Y table stepping
//! every 0.5 ms, with noise), each on its own thread of this process, and the real control plane
//! (`controller::plane::serve` on its Unix socket) sending requests into the loop while it runs
//! (`status`, `stats`, `record`, `arm`, `start`, `hold`, `set-period`, `stop`), besides a
//! scripted period swap, and the plant publishing its true state between the samples to the
//! daemon's collector (`runtime::truth`), and the daemon's feed on the collector's thread
//! (`controller::feed`: `trace.mcap` written, the live view served to Foxglove's WebSocket and
//! streamed to a `subscribe` client that reads it all along). Each loop thread reads its own allocation count at
//! its loop's first and last iteration (`bus::probe`), over at least 10 000 controller ticks
//! and 10 000 plant steps. Between the two marks there is no allocation at all: none of the loops' own and none
//! of iceoryx2's (its sends, on the bus's service flavour `bus::svc::PairService`, take a loan's
//! shared state from the thread's pool). Timing is not asserted: the fault limits are tolerant,
//! the test is about allocation.

use bus::probe::LoopProbe;
use controller::plane::{PlaneContext, bind, request, serve};
use nalgebra::{Matrix2x4, Vector2, Vector4};
use pair_tests::alloc::allocations;
use plant_model::config::{NoiseConfig, PlantConfig, PlantMode};
use plant_model::presets::Preset;
use runtime::rt::{Drive, LoopSettings, run_loop};
use runtime::schedule::{Schedule, ScheduleEntry};
use runtime::swap::ScriptedSwap;
use runtime::tick::{ApproachTicks, FaultLimits, SafeAction, Ticker};
use serde_json::Value;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

/// The loop thread's allocation count at its loop's marks, and how often each mark came.
struct Marks {
    first: AtomicU64,
    last: AtomicU64,
    firsts: AtomicU64,
    lasts: AtomicU64,
}

impl Marks {
    const fn new() -> Self {
        Self {
            first: AtomicU64::new(0),
            last: AtomicU64::new(0),
            firsts: AtomicU64::new(0),
            lasts: AtomicU64::new(0),
        }
    }

    /// (marks seen, allocations from the first mark to the last).
    fn read(&self) -> ((u64, u64), u64) {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        (
            (l(&self.firsts), l(&self.lasts)),
            l(&self.last).wrapping_sub(l(&self.first)),
        )
    }
}

impl LoopProbe for Marks {
    fn first(&self) {
        self.first.store(allocations(), Ordering::Relaxed);
        self.firsts.fetch_add(1, Ordering::Relaxed);
    }
    fn last(&self) {
        self.last.store(allocations(), Ordering::Relaxed);
        self.lasts.fetch_add(1, Ordering::Relaxed);
    }
}

static CONTROLLER: Marks = Marks::new();
static PLANT: Marks = Marks::new();

/// The X-Y table (thesis (29a): `x'' = -v x' + b u`, v = (2, 3) 1/s, b = (1, 1.5)).
const V: [f64; 2] = [2.0, 3.0];
const B: [f64; 2] = [1.0, 1.5];
/// The motion: a rest-to-rest quintic to (0.3, 0.2) m in 4 s (a multiple of every period).
const MOTION_MS: u64 = 4_000;
const END: [f64; 2] = [0.3, 0.2];
const PERIODS_MS: [u64; 3] = [1, 2, 5];

/// A PD tracker with the model's feed-forward on a period of `period_ms` (`wn` = 10 rad/s,
/// critically damped): one entry per interval of the motion and the hold entry. The 2 ms one is
/// sampled unequally (thesis (19c)): 1 ms over the first second, then 2 ms.
fn schedule(period_ms: u64) -> Schedule<4, 2> {
    let wn: f64 = 10.0;
    let gain = Matrix2x4::new(
        wn * wn / B[0],
        0.0,
        (2.0 * wn - V[0]) / B[0],
        0.0,
        0.0,
        wn * wn / B[1],
        0.0,
        (2.0 * wn - V[1]) / B[1],
    );
    let tf = MOTION_MS as f64 * 1e-3;
    let times_ms: Vec<u64> = if period_ms == 2 {
        (0..1000).chain((1000..=MOTION_MS).step_by(2)).collect()
    } else {
        (0..=MOTION_MS / period_ms).map(|k| k * period_ms).collect()
    };
    let entries = times_ms
        .iter()
        .map(|&t_ms| {
            let s = t_ms as f64 * 1e-3 / tf;
            let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let dp = 30.0 * s * s * (1.0 - s) * (1.0 - s) / tf;
            let ddp = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (tf * tf);
            let u = |i: usize| (END[i] * ddp + V[i] * END[i] * dp) / B[i];
            ScheduleEntry {
                gain,
                gain_u: nalgebra::SMatrix::zeros(),
                u_ff: Vector2::new(u(0), u(1)),
                x_ref: Vector4::new(END[0] * p, END[1] * p, END[0] * dp, END[1] * dp),
            }
        })
        .collect();
    let s = Schedule::new(period_ms * 1_000_000, entries, Vector2::zeros()).unwrap();
    if period_ms == 2 {
        s.with_instants(times_ms.iter().map(|t| t * 1_000_000).collect())
            .unwrap()
    } else {
        s
    }
}

fn ticker() -> Ticker<4, 2> {
    let [first, others @ ..] = PERIODS_MS;
    Ticker::new(
        schedule(first),
        Vector2::new(10.0, 10.0),
        Some(ApproachTicks {
            tolerance: 0.01,
            settle_ticks: 20,
            timeout_ticks: 120_000,
        }),
        MOTION_MS / first,
    )
    .with_other_periods(others.iter().map(|&p| schedule(p)).collect())
    .with_faults(FaultLimits {
        // Tolerant: a stalled shared machine must not trip the run (every stale tick is still
        // a tick of the loop, and a trip would be too: `arm` clears it).
        stale_ticks: 2_000,
        max_sample_age_ns: 2_000_000_000,
        following_error: None,
        safe_action: SafeAction::ZeroTorque,
        arm_after_samples: 3,
    })
    .start_disarmed()
}

fn plant_config() -> PlantConfig {
    PlantConfig {
        mode: PlantMode::Realtime {
            step: Duration::from_micros(500),
        },
        noise: Some(NoiseConfig {
            seed: 7,
            stream: 0,
            x0_covariance: None,
            system_intensity: Some(vec![
                vec![0.0; 4],
                vec![0.0; 4],
                vec![0.0, 0.0, 1e-4, 0.0],
                vec![0.0, 0.0, 0.0, 1e-4],
            ]),
            measurement_covariance: Some(vec![
                vec![4e-10, 0.0, 0.0, 0.0],
                vec![0.0, 4e-10, 0.0, 0.0],
                vec![0.0, 0.0, 4e-6, 0.0],
                vec![0.0, 0.0, 0.0, 4e-6],
            ]),
        }),
        // No controlled stop while the controller's thread is being joined.
        watchdog_periods: 100_000,
        // The true state between the samples every 1 ms: a point every second step, a batch
        // published on most passes of the loop.
        true_state_every_ns: Some(1_000_000),
        ..PlantConfig::preset_defaults(Preset::XyTable, vec![0.0; 4])
    }
}

/// The control plane as `controller ctl` talks to it: one request line, its reply.
struct Ctl<'a> {
    path: &'a Path,
    id: u64,
}

impl Ctl<'_> {
    fn ask(&mut self, req: &str, args: Option<Value>) -> Value {
        self.id += 1;
        let mut line = serde_json::json!({ "id": self.id, "req": req });
        if let Some(a) = args {
            line["args"] = a;
        }
        let reply = request(self.path, &line.to_string(), Duration::from_secs(10))
            .unwrap_or_else(|e| panic!("{req}: {e}"));
        let v: Value = serde_json::from_str(&reply).unwrap_or_else(|e| panic!("{reply}: {e}"));
        assert_eq!(v["id"], self.id, "{v}");
        v
    }

    /// A request the loop must accept.
    #[track_caller]
    fn ok(&mut self, req: &str, args: Option<Value>) -> Value {
        let v = self.ask(req, args);
        assert_eq!(v["ok"], true, "{req}: {v}");
        v["result"].clone()
    }

    /// A request the loop may refuse in the state a loaded machine leaves it in (a refusal is
    /// the loop's reply too): accepted or not.
    fn try_ok(&mut self, req: &str, args: Option<Value>) -> bool {
        let v = self.ask(req, args);
        if v["ok"] != true {
            assert!(v["error"]["code"].is_string(), "{req}: {v}");
        }
        v["ok"] == true
    }

    fn status(&mut self) -> Value {
        self.ok("status", None)
    }

    /// Poll `status` until `done` (at most a minute: a loaded machine is slow, never wrong).
    #[track_caller]
    fn wait_for(&mut self, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let give_up = Instant::now() + Duration::from_secs(60);
        loop {
            let s = self.status();
            if done(&s) {
                return s;
            }
            assert!(Instant::now() < give_up, "waiting for {what}: {s}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn set_period(&mut self, ms: u64) -> bool {
        self.try_ok(
            "set-period",
            Some(serde_json::json!({ "period": format!("{ms}ms") })),
        )
    }
}

/// `arm`, once the loop has seen enough valid samples.
fn arm(ctl: &mut Ctl) {
    let give_up = Instant::now() + Duration::from_secs(60);
    loop {
        let v = ctl.ask("arm", None);
        if v["ok"] == true {
            return;
        }
        assert_eq!(v["error"]["code"], "no_valid_samples", "arm: {v}");
        assert!(Instant::now() < give_up, "arm: {v}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Wait until the controller's loop has made its sample subscriber, command publisher and
/// command notifier (it then waits for the plant's first sample).
fn wait_for_controller_ports(instance: &str) {
    use iceoryx2::service::port_factory::PortFactory;
    let node = bus::node(instance, "watch").unwrap();
    let samples = bus::sample_service(&node, instance).unwrap();
    let commands = bus::command_service(&node, instance).unwrap();
    let event = bus::event_service(&node, instance, msgs::TOPIC_COMMAND_EVENT).unwrap();
    let give_up = Instant::now() + Duration::from_secs(60);
    while samples.dynamic_config().number_of_subscribers() == 0
        || commands.dynamic_config().number_of_publishers() == 0
        || event.dynamic_config().number_of_notifiers() == 0
    {
        assert!(Instant::now() < give_up, "the controller's ports");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn ticks(s: &Value) -> u64 {
    s["counters"]["ticks"].as_u64().unwrap()
}

#[test]
fn both_real_time_loops_allocate_nothing_from_first_tick_to_last() {
    const MIN_TICKS: u64 = 10_000;
    let instance = pair_tests::unique_instance("loop-no-alloc");
    // Dropped last: removes the instance\'s files, also when the test fails midway.
    let _domain = bus::DomainGuard::new(&instance).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let plant_stop = Arc::new(AtomicBool::new(false));
    let live = Arc::new(runtime::telemetry::Live::default());
    let periods_ns: Vec<u64> = PERIODS_MS.iter().map(|p| p * 1_000_000).collect();
    // The daemon's feed: trace.mcap and the live view (at 200 Hz), fed by the collector.
    let feed_dir = pair_tests::scratch_dir(&format!("{instance}-feed"));
    let (feed_sink, view) = controller::feed::feed(
        &feed_dir,
        "xy-table",
        4,
        2,
        200.0,
        live.clone(),
        Default::default(),
    )
    .unwrap();

    // The plane (a tokio thread, as the daemon has it), bound before the loop starts.
    let (loop_link, plane_link) = runtime::swap::link();
    let (listener_std, socket) = {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let _guard = rt.enter();
        let (l, p) = bind(&instance).unwrap();
        (l.into_std().unwrap(), p)
    };
    let ctx = Arc::new(PlaneContext {
        instance: instance.clone(),
        model: "xy-table".into(),
        mode: "realtime".into(),
        live: live.clone(),
        periods_ns: periods_ns.clone(),
        input_delay_ns: 0,
        k_final: MOTION_MS / PERIODS_MS[0],
        started: Instant::now(),
        stop: stop.clone(),
        load: Default::default(),
        view: view.clone(),
        foxglove: None,
    });
    let (plane_quit, quit_rx) = tokio::sync::oneshot::channel::<()>();
    let plane = std::thread::Builder::new()
        .name("plane".into())
        .spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let listener = tokio::net::UnixListener::from_std(listener_std).unwrap();
                // The Foxglove server on the plane's runtime, as the daemon has it.
                let (server, _) = view
                    .serve("127.0.0.1:0".parse().unwrap(), "no-alloc")
                    .await
                    .unwrap();
                tokio::select! {
                    () = serve(listener, ctx, plane_link) => {}
                    _ = quit_rx => {}
                }
                server.stop().wait().await;
            });
        })
        .unwrap();

    let ready = Arc::new(AtomicBool::new(false));
    let settings = LoopSettings {
        instance: instance.clone(),
        drive: Drive::Realtime,
        bus_timeout: Duration::from_secs(30),
        rt: Default::default(),
        spin: Duration::ZERO,
        sample_wait: None,
        trace_capacity: 2_000,
        trace_out: None,
        contact: Default::default(),
        live: live.clone(),
        // Off the 5 ms grid at 1.001 s: one shortened interval, then the new period (only
        // while the motion runs, so in the first motion).
        swaps: vec![ScriptedSwap {
            at_ns: 1_001_000_000,
            period_ns: 5_000_000,
        }],
        stay: true,
        sink: Some(runtime::telemetry::sink_slot(Box::new(feed_sink))),
    };
    let controller = {
        let (stop, ready) = (stop.clone(), ready.clone());
        std::thread::Builder::new()
            .name("rt-loop".into())
            .spawn(move || {
                bus::probe::install(&CONTROLLER);
                run_loop(ticker(), &settings, Some(loop_link), &stop, || {
                    ready.store(true, Ordering::Relaxed)
                })
            })
            .unwrap()
    };

    // The controller's ports first: the plant, made after them, connects to them as it makes
    // its own (a port that is up first connects to a later peer at its next send or receive,
    // inside its loop; the controller connects to the plant's before its first tick).
    wait_for_controller_ports(&instance);
    // The daemon's true-state collector, subscribed before the plant makes its publisher.
    let truth_dir = pair_tests::scratch_dir(&instance);
    let truth = runtime::truth::TruthCollector::start(&instance, &truth_dir, 4).unwrap();
    let plant = {
        let (instance, stop) = (instance.clone(), plant_stop.clone());
        std::thread::Builder::new()
            .name("plant-rt".into())
            .spawn(move || {
                bus::probe::install(&PLANT);
                plant_sim::process::run(&plant_config(), &instance, &stop)
            })
            .unwrap()
    };

    let give_up = Instant::now() + Duration::from_secs(60);
    while !ready.load(Ordering::Relaxed) {
        assert!(
            !controller.is_finished() && Instant::now() < give_up,
            "the loop did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    // A client of the live feed all along: it reads every line until the daemon is gone.
    let subscriber = {
        let socket = socket.clone();
        std::thread::spawn(move || {
            use std::io::{BufRead, Write};
            let mut s = std::os::unix::net::UnixStream::connect(&socket).unwrap();
            s.write_all(b"{\"id\":1,\"req\":\"subscribe\"}\n").unwrap();
            let mut lines = 0u64;
            for line in std::io::BufReader::new(s).lines() {
                match line {
                    Ok(_) => lines += 1,
                    Err(_) => break,
                }
            }
            lines
        })
    };

    // The daemon's life: arm, approach, start, swap and hold while moving, done; again until
    // the loop has run its ticks.
    let mut ctl = Ctl {
        path: &socket,
        id: 0,
    };
    let (mut motions, mut holds, mut plane_swaps) = (0u32, 0u32, 0u32);
    loop {
        ctl.ok("stats", None);
        arm(&mut ctl);
        ctl.wait_for("at start", |s| s["at_start"] == true);
        let s = ctl.ok("start", None);
        assert_eq!(s["state"], "running", "{s}");
        motions += 1;
        std::thread::sleep(Duration::from_millis(300));
        plane_swaps += u32::from(ctl.set_period(2));
        ctl.ok("record", Some(serde_json::json!({ "action": "stop" })));
        if ctl.try_ok("hold", None) {
            holds += 1;
            std::thread::sleep(Duration::from_millis(200));
            assert_eq!(ctl.status()["state"], "holding");
            ctl.ok("start", None);
        }
        ctl.ok("record", Some(serde_json::json!({ "action": "start" })));
        std::thread::sleep(Duration::from_millis(1_500));
        plane_swaps += u32::from(ctl.set_period(1));
        // A period without a table is refused by the plane (the loop never sees it).
        let v = ctl.ask("set-period", Some(serde_json::json!({ "period": "3ms" })));
        assert_eq!(v["error"]["code"], "unavailable_period", "{v}");
        let s = ctl.wait_for("the motion's end", |s| {
            s["phase"] != "run" && s["phase"] != "hold"
        });
        if ticks(&s) >= MIN_TICKS + 500 {
            break;
        }
    }
    ctl.ok("stats", None);
    ctl.ok("stop", None);

    let report = controller.join().unwrap().unwrap();
    plant_stop.store(true, Ordering::Relaxed);
    let plant_stats = plant.join().unwrap().unwrap();
    let truth = truth.finish().unwrap();
    let _ = std::fs::remove_dir_all(&truth_dir);
    let _ = plane_quit.send(());
    plane.join().unwrap();
    let _ = std::fs::remove_file(&socket);
    let feed_lines = subscriber.join().unwrap();
    let mcap_bytes = std::fs::metadata(feed_dir.join(controller::feed::MCAP_FILE))
        .map(|m| m.len())
        .unwrap_or(0);
    let _ = std::fs::remove_dir_all(&feed_dir);

    let ticked = live.ticks.load(Ordering::Relaxed);
    let swaps = live.swaps.load(Ordering::Relaxed);
    eprintln!(
        "controller: {ticked} ticks ({} missed deadlines, trip {:?}), {motions} motions, \
         {holds} holds, {swaps} swaps ({plane_swaps} from the plane); plant: {} samples, \
         {} commands applied, {} missed steps",
        report.missed_deadlines,
        report.ticker.trip(),
        plant_stats.samples,
        plant_stats.commands_applied,
        plant_stats.missed_steps,
    );
    assert!(ticked >= MIN_TICKS, "{ticked} ticks");
    assert!(plant_stats.samples >= MIN_TICKS, "{plant_stats:?}");
    assert!(
        plant_stats.commands_applied >= MIN_TICKS / 2,
        "{plant_stats:?}"
    );
    assert!(
        swaps >= 2 && plane_swaps >= 1,
        "{swaps} swaps, {plane_swaps} by the plane"
    );
    assert_eq!(report.telemetry.records, ticked);
    // The feed ran beside the loop: the MCAP took messages, the subscriber read lines.
    let sink = report.telemetry.sink_report.clone().unwrap();
    eprintln!("feed: {sink:?}, trace.mcap {mcap_bytes} bytes, {feed_lines} subscribe lines");
    assert!(sink.error.is_none(), "{sink:?}");
    assert!(sink.messages >= MIN_TICKS, "{sink:?}");
    assert!(
        mcap_bytes > 0 && feed_lines > 100,
        "{mcap_bytes} {feed_lines}"
    );
    // The plant published its true state all along (after the first command), and the
    // collector had every batch.
    eprintln!("true state between the samples: {truth:?}");
    assert!(truth.points >= MIN_TICKS, "{truth:?}");
    assert_eq!(
        (truth.batches_lost, truth.points_dropped),
        (0, 0),
        "{truth:?}"
    );

    // Nothing, on either loop thread, from its first tick (step) to its last: no tick, step,
    // swap, request or reply allocates, and no send either (the bus's service flavour takes a
    // loan's shared state from the thread's pool, where iceoryx2's `ipc::Service` makes one
    // `Rc` per send: `bus::svc`).
    let (marks, allocs) = CONTROLLER.read();
    assert_eq!(marks, (1, 1), "the controller's loop marks");
    assert_eq!(
        allocs, 0,
        "allocations on the controller's loop thread over {ticked} ticks"
    );
    let (marks, allocs) = PLANT.read();
    assert_eq!(marks, (1, 1), "the plant's loop marks");
    assert_eq!(
        allocs, 0,
        "allocations on the plant's loop thread over {} samples",
        plant_stats.samples
    );
}

#[test]
fn the_marks_see_an_allocation_between_them() {
    // Guard against a probe or a counter that cannot fail.
    static M: Marks = Marks::new();
    bus::probe::install(&M);
    bus::probe::first();
    let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(16));
    drop(v);
    bus::probe::last();
    bus::probe::uninstall();
    let (marks, allocs) = M.read();
    assert_eq!((marks, allocs), ((1, 1), 1));
}
