//! The UDP backend: frames to and from a device over a non-blocking `std::net::UdpSocket` (the
//! stub device on loopback, or any device speaking [`super::frame`]). Stack buffers only: no
//! allocation per frame.

use crate::hw::frame::{ACTUATOR_LEN, ActuatorFrame, Fresh, SENSOR_LEN, SensorFrame, SeqCheck};
use crate::hw::{HardwareBackend, HwError, LinkStats, io};
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};

/// Larger than any frame, so a long datagram is seen as long (not truncated to a frame).
const RX_BUFFER: usize = 256;

pub struct UdpBackend {
    socket: UdpSocket,
    /// The device's address: configured, or learnt from its first valid frame.
    peer: Option<SocketAddr>,
    seq: SeqCheck,
    stats: LinkStats,
}

impl UdpBackend {
    /// Bind `local` (port 0: any free port); `peer` is the device's address when known.
    pub fn bind(local: SocketAddr, peer: Option<SocketAddr>) -> Result<Self, HwError> {
        let socket = UdpSocket::bind(local).map_err(io(format!("bind {local}")))?;
        socket
            .set_nonblocking(true)
            .map_err(io("set the socket non-blocking"))?;
        Ok(Self {
            socket,
            peer,
            seq: SeqCheck::default(),
            stats: LinkStats::default(),
        })
    }

    pub fn local_addr(&self) -> Result<SocketAddr, HwError> {
        self.socket.local_addr().map_err(io("local address"))
    }

    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }
}

impl HardwareBackend for UdpBackend {
    fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError> {
        let Some(peer) = self.peer else {
            return Ok(());
        };
        let mut buf = [0u8; ACTUATOR_LEN];
        frame.encode(&mut buf);
        match self.socket.send_to(&buf, peer) {
            Ok(_) => self.stats.frames_sent += 1,
            Err(e) if is_transient(e.kind()) => self.stats.send_errors += 1,
            Err(e) => return Err(io(format!("send to {peer}"))(e)),
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Option<SensorFrame>, HwError> {
        let mut newest = None;
        let mut buf = [0u8; RX_BUFFER];
        loop {
            let (n, from) = match self.socket.recv_from(&mut buf) {
                Ok(r) => r,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if is_transient(e.kind()) => {
                    self.stats.send_errors += 1;
                    continue;
                }
                Err(e) => return Err(io("receive")(e)),
            };
            let frame = match SensorFrame::decode(&buf[..n]) {
                Ok(f) => f,
                Err(e) => {
                    self.stats.refused(e);
                    continue;
                }
            };
            match self.seq.check(frame.seq) {
                Ok(Fresh::Next { lost }) => self.stats.frames_lost += lost,
                Ok(Fresh::Restart) => self.stats.device_restarts += 1,
                Err(e) => {
                    self.stats.refused(e);
                    continue;
                }
            }
            self.stats.frames_received += 1;
            if self.peer.is_none() {
                self.peer = Some(from);
            }
            newest = Some(frame);
        }
        const { assert!(SENSOR_LEN < RX_BUFFER) };
        Ok(newest)
    }

    fn link(&self) -> LinkStats {
        self.stats
    }
}

/// Errors a datagram socket reports for a peer that is not there (yet), or a full buffer.
fn is_transient(kind: ErrorKind) -> bool {
    matches!(
        kind,
        ErrorKind::ConnectionRefused | ErrorKind::WouldBlock | ErrorKind::ConnectionReset
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hw::frame::SENSOR_LEN;

    #[test]
    fn refuses_and_counts_bad_old_and_duplicate_datagrams_and_learns_the_peer() {
        let mut b = UdpBackend::bind("127.0.0.1:0".parse().unwrap(), None).unwrap();
        let dev = UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = b.local_addr().unwrap();
        let send = |f: &SensorFrame, corrupt: bool| {
            let mut buf = [0u8; SENSOR_LEN];
            f.encode(&mut buf);
            if corrupt {
                buf[40] ^= 1;
            }
            dev.send_to(&buf, to).unwrap();
        };
        let mut f = SensorFrame {
            seq: 1,
            n_channels: 4,
            ..Default::default()
        };
        // Nothing is sent before the device is known.
        b.write(&ActuatorFrame::default()).unwrap();
        assert_eq!(b.link().frames_sent, 0);
        send(&f, false);
        f.seq = 2;
        send(&f, false);
        send(&f, false); // duplicate
        f.seq = 5; // 3 and 4 lost
        send(&f, true); // corrupted
        send(&f, false);
        f.seq = 4; // late
        send(&f, false);
        dev.send_to(&[0u8; 10], to).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let got = b.read().unwrap().unwrap();
        assert_eq!(got.seq, 5);
        assert_eq!(b.read().unwrap(), None);
        let s = b.link();
        assert_eq!(
            (
                s.frames_received,
                s.frames_duplicate,
                s.frames_corrupted,
                s.frames_lost,
                s.frames_late,
                s.frames_wrong_length
            ),
            (3, 1, 1, 2, 1, 1)
        );
        assert_eq!(b.peer(), Some(dev.local_addr().unwrap()));
        b.write(&ActuatorFrame::default()).unwrap();
        let mut buf = [0u8; 64];
        dev.set_read_timeout(Some(std::time::Duration::from_secs(2)))
            .unwrap();
        let (n, _) = dev.recv_from(&mut buf).unwrap();
        assert_eq!(
            ActuatorFrame::decode(&buf[..n]),
            Ok(ActuatorFrame::default())
        );
    }
}
