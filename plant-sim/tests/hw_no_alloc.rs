//! The hardware path's per-cycle pieces allocate nothing: the UDP backend's send and receive
//! (with refused frames among them), its SYNCs and their answers, the frame codec, the
//! calibration, and the loopback backend, thousands of cycles under a counting global
//! allocator that counts per thread.

use msgs::{MAX_INPUTS, MAX_OUTPUTS};
use plant_model::calibration::{ActuatorCal, Calibration, SensorCal};
use plant_sim::hw::HardwareBackend;
use plant_sim::hw::frame::{ActuatorFrame, SENSOR_LEN, SensorFrame, SyncFrame, control, status};
use plant_sim::hw::loopback::Loopback;
use plant_sim::hw::udp::UdpBackend;
use std::net::UdpSocket;

#[global_allocator]
static GLOBAL: pair_tests::alloc::Counting = pair_tests::alloc::Counting;

use pair_tests::alloc::allocations;

fn calibration() -> Calibration {
    let a = ActuatorCal {
        counts_per_unit: 3276.7,
        offset_counts: 0,
        sign: 1.0,
        dac_min_counts: -32768,
        dac_max_counts: 32767,
        limit_si: 10.0,
    };
    let s = SensorCal {
        counts_per_unit: 1e5,
        offset_counts: 1000,
        sign: -1.0,
    };
    Calibration {
        actuators: vec![a, a],
        sensors: vec![s; 4],
    }
}

#[test]
fn a_backend_cycle_allocates_nothing() {
    let cal = calibration();
    let mut udp = UdpBackend::bind("127.0.0.1:0".parse().unwrap(), None).unwrap();
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device.set_nonblocking(true).unwrap();
    let to = udp.local_addr().unwrap();
    let mut lb = Loopback::new(cal.clone());
    let mut y = [0.0; MAX_OUTPUTS];
    let mut dev_buf = [0u8; 64];
    // Warm-up: the first frame teaches the backend the device's address.
    let mut buf = [0u8; SENSOR_LEN];
    SensorFrame::default().encode(&mut buf);
    device.send_to(&buf, to).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(20));
    let _ = udp.read().unwrap();

    let before = allocations();
    for k in 1..=5_000u64 {
        // The device's side: a sensor frame, every 7th corrupted, every 11th sent twice, every
        // 10th the answer to a SYNC.
        let answer = k.is_multiple_of(10);
        let f = SensorFrame {
            seq: k,
            ack_seq: k - 1,
            n_channels: 4,
            counts: [k as i32, 2, 3, 4, 0, 0, 0, 0],
            status: if answer { status::SYNC_ANSWER } else { 0 },
            sync_seq: k / 10,
            latched_mono_ns: k,
            ..Default::default()
        };
        f.encode(&mut buf);
        if k % 7 == 0 {
            buf[40] ^= 1;
        }
        device.send_to(&buf, to).unwrap();
        if k % 11 == 0 {
            device.send_to(&buf, to).unwrap();
        }
        // The backend's cycle: newest frame, calibration, set-points out.
        if let Some(f) = udp.read_sync().unwrap() {
            cal.decode_outputs(&f.counts, &mut y);
        }
        if let Some(f) = udp.read().unwrap() {
            cal.decode_outputs(&f.counts, &mut y);
        }
        let sync = SyncFrame {
            seq: k,
            sample_at_mono_ns: k,
        };
        if answer {
            udp.sync(&sync).unwrap();
            lb.sync(&sync).unwrap();
            let _ = lb.read_sync().unwrap();
        }
        let mut out = ActuatorFrame {
            seq: k,
            control: control::ENABLE,
            n_channels: 2,
            counts: [0; MAX_INPUTS],
        };
        cal.encode_inputs(&[1.0, -(k as f64) * 1e-3], &mut out.counts);
        udp.write(&out).unwrap();
        while let Ok((n, _)) = device.recv_from(&mut dev_buf) {
            let b = &dev_buf[..n];
            assert!(ActuatorFrame::decode(b).is_ok() || SyncFrame::decode(b).is_ok());
        }
        lb.write(&out).unwrap();
        let _ = lb.read().unwrap();
    }
    let n = allocations() - before;
    let link = udp.link();
    assert_eq!(n, 0, "{n} allocations in 5000 cycles");
    assert!(
        link.frames_corrupted > 0 && link.frames_received > 1000,
        "{link:?}"
    );
}
