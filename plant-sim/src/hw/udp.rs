//! The UDP backend: frames to and from a device over a non-blocking `std::net::UdpSocket` (the
//! stub device on loopback, or any device speaking [`super::frame`]). Stack buffers only: no
//! allocation per frame.

use crate::hw::frame::{
    ACTUATOR_LEN, ActuatorFrame, Fresh, SENSOR_LEN, SYNC_LEN, SensorFrame, SeqCheck, SyncFrame,
    status,
};
use crate::hw::{HardwareBackend, HwError, LinkStats, io};
use std::io::ErrorKind;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::{AsFd, BorrowedFd};

/// Larger than any frame, so a long datagram is seen as long (not truncated to a frame).
const RX_BUFFER: usize = 256;

pub struct UdpBackend {
    socket: UdpSocket,
    /// The device's address: configured, or learnt from its first valid frame.
    peer: Option<SocketAddr>,
    seq: SeqCheck,
    stats: LinkStats,
    /// The newest fresh frame received and not yet taken by [`HardwareBackend::read`].
    newest: Option<SensorFrame>,
    /// The newest fresh SYNC answer not yet taken by [`HardwareBackend::read_sync`].
    sync_answer: Option<SensorFrame>,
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
            newest: None,
            sync_answer: None,
        })
    }

    pub fn local_addr(&self) -> Result<SocketAddr, HwError> {
        self.socket.local_addr().map_err(io("local address"))
    }

    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Send a frame to the device, if it is known.
    fn send(&mut self, buf: &[u8]) -> Result<(), HwError> {
        let Some(peer) = self.peer else {
            return Ok(());
        };
        match self.socket.send_to(buf, peer) {
            Ok(_) => self.stats.frames_sent += 1,
            Err(e) if is_transient(e.kind()) => self.stats.send_errors += 1,
            Err(e) => return Err(io(format!("send to {peer}"))(e)),
        }
        Ok(())
    }

    /// Take every waiting datagram: the fresh ones into `newest` (and `sync_answer`), the
    /// others refused and counted.
    fn drain(&mut self) -> Result<(), HwError> {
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
            self.newest = Some(frame);
            if frame.status & status::SYNC_ANSWER != 0 {
                self.sync_answer = Some(frame);
            }
        }
        const { assert!(SENSOR_LEN < RX_BUFFER) };
        Ok(())
    }
}

impl HardwareBackend for UdpBackend {
    fn write(&mut self, frame: &ActuatorFrame) -> Result<(), HwError> {
        let mut buf = [0u8; ACTUATOR_LEN];
        frame.encode(&mut buf);
        self.send(&buf)
    }

    fn read(&mut self) -> Result<Option<SensorFrame>, HwError> {
        self.drain()?;
        Ok(self.newest.take())
    }

    fn link(&self) -> LinkStats {
        self.stats
    }

    fn sync(&mut self, frame: &SyncFrame) -> Result<(), HwError> {
        let mut buf = [0u8; SYNC_LEN];
        frame.encode(&mut buf);
        self.send(&buf)
    }

    fn read_sync(&mut self) -> Result<Option<SensorFrame>, HwError> {
        self.drain()?;
        Ok(self.sync_answer.take())
    }

    fn fd(&self) -> Option<BorrowedFd<'_>> {
        Some(self.socket.as_fd())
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
        assert_eq!(b.read_sync().unwrap(), None, "no SYNC answer among them");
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
        // A SYNC goes out; its answer, then a cycle frame: the answer is kept for
        // `read_sync` although `read` takes the newer cycle frame.
        b.sync(&SyncFrame {
            seq: 1,
            sample_at_mono_ns: 77,
        })
        .unwrap();
        let (n, _) = dev.recv_from(&mut buf).unwrap();
        assert_eq!(
            SyncFrame::decode(&buf[..n]),
            Ok(SyncFrame {
                seq: 1,
                sample_at_mono_ns: 77
            })
        );
        f.seq = 6;
        f.status = status::SYNC_ANSWER;
        f.sync_seq = 1;
        f.latched_mono_ns = 77;
        send(&f, false);
        f.seq = 7;
        f.status = 0;
        send(&f, false);
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert_eq!(b.read().unwrap().map(|f| f.seq), Some(7));
        let answer = b.read_sync().unwrap().unwrap();
        assert_eq!(
            (answer.seq, answer.sync_seq, answer.latched_mono_ns),
            (6, 1, 77)
        );
        assert_eq!(b.read_sync().unwrap(), None);
    }
}
