//! The Unix-domain-socket transport of `sarex bench hop`: length-prefixed bincode frames, the
//! route a user would otherwise pick between two processes.

use std::io::{ErrorKind, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::{Duration, Instant};

use super::{PEER_TIMEOUT, Peer, Recorder, STOP, Setup, measurement_name, say_ready};
use crate::cli::{BenchPeerArgs, HopMode, HopTransport};

/// One message: what a user would declare, serde-derived, encoded whole.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Frame {
    sequence: u64,
    /// `size - 8` bytes, the sequence number in the last 8.
    data: Vec<u8>,
}

impl Frame {
    fn new(size: usize) -> Frame {
        Frame {
            sequence: 0,
            data: vec![0; size.saturating_sub(8).max(8)],
        }
    }

    fn fill(&mut self, sequence: u64) {
        self.sequence = sequence;
        let n = self.data.len();
        self.data[n - 8..].copy_from_slice(&sequence.to_le_bytes());
    }

    fn check(&self) -> anyhow::Result<u64> {
        let n = self.data.len();
        anyhow::ensure!(
            n >= 8 && self.data[n - 8..] == self.sequence.to_le_bytes(),
            "a torn UDS frame"
        );
        Ok(self.sequence)
    }
}

/// A connected socket; in busy mode it is non-blocking and every read and write spins.
struct Link {
    stream: UnixStream,
    busy: bool,
    send_buf: Vec<u8>,
    receive_buf: Vec<u8>,
}

impl Link {
    fn new(stream: UnixStream, mode: HopMode, timeout: Duration) -> anyhow::Result<Link> {
        let busy = mode == HopMode::Busy;
        stream.set_nonblocking(busy)?;
        stream.set_read_timeout(Some(timeout))?;
        stream.set_write_timeout(Some(timeout))?;
        Ok(Link {
            stream,
            busy,
            send_buf: Vec::new(),
            receive_buf: Vec::new(),
        })
    }

    /// Encodes `frame` after a 4-byte length and writes it.
    fn send(&mut self, frame: &Frame) -> anyhow::Result<()> {
        self.send_buf.clear();
        self.send_buf.extend_from_slice(&[0; 4]);
        bincode::serde::encode_into_std_write(frame, &mut self.send_buf, bincode::config::standard())?;
        let len = u32::try_from(self.send_buf.len() - 4)?;
        self.send_buf[..4].copy_from_slice(&len.to_le_bytes());
        let mut rest = &self.send_buf[..];
        let started = Instant::now();
        while !rest.is_empty() {
            match self.stream.write(rest) {
                Ok(0) => anyhow::bail!("the socket closed"),
                Ok(n) => rest = &rest[n..],
                Err(e) if e.kind() == ErrorKind::WouldBlock && self.busy => {
                    anyhow::ensure!(started.elapsed() < PEER_TIMEOUT, "write timed out");
                    std::hint::spin_loop();
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    fn read_exact(&mut self, len: usize, timeout: Duration) -> anyhow::Result<()> {
        self.receive_buf.resize(len, 0);
        let mut done = 0;
        let started = Instant::now();
        while done < len {
            match self.stream.read(&mut self.receive_buf[done..]) {
                Ok(0) => anyhow::bail!("the socket closed"),
                Ok(n) => done += n,
                Err(e) if e.kind() == ErrorKind::WouldBlock && self.busy => {
                    anyhow::ensure!(started.elapsed() < timeout, "read timed out");
                    std::hint::spin_loop();
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    /// Reads one length-prefixed frame and decodes it.
    fn receive(&mut self, timeout: Duration) -> anyhow::Result<Frame> {
        self.read_exact(4, timeout)?;
        let len = u32::from_le_bytes(self.receive_buf[..4].try_into()?) as usize;
        self.read_exact(len, timeout)?;
        let (frame, _) = bincode::serde::decode_from_slice(&self.receive_buf, bincode::config::standard())?;
        Ok(frame)
    }
}

/// The measuring side: listens on a socket in the run directory, starts the peer, and times
/// encode → write → (peer: read, decode, encode, write) → read → decode.
pub fn initiator(size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    let path = setup
        .dir
        .join(format!("{}.sock", measurement_name("uds", size, setup.mode)));
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path)?;
    listener.set_nonblocking(true)?;
    let mut peer = Peer::spawn(HopTransport::Uds, setup.mode, size, setup.prefix, &path)?;
    let started = Instant::now();
    let stream = loop {
        match listener.accept() {
            Ok((stream, _)) => break stream,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                anyhow::ensure!(!peer.exited(), "the bench peer exited before connecting");
                anyhow::ensure!(started.elapsed() < PEER_TIMEOUT, "the bench peer did not connect");
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(e.into()),
        }
    };
    peer.ready()?;
    let mut link = Link::new(stream, setup.mode, PEER_TIMEOUT)?;
    let mut frame = Frame::new(size);
    let mut recorder = setup.rounds.recorder();
    for sequence in 0..setup.rounds.total() {
        let sent = Instant::now();
        frame.fill(sequence);
        link.send(&frame)?;
        let echo = link.receive(PEER_TIMEOUT)?;
        anyhow::ensure!(echo.check()? == sequence, "echo out of order");
        recorder.record(sent.elapsed());
    }
    frame.fill(STOP);
    link.send(&frame)?;
    peer.finish()?;
    let _ = std::fs::remove_file(&path);
    Ok(recorder)
}

/// The echoing side: decodes every frame and re-encodes it back.
pub fn peer(args: &BenchPeerArgs) -> anyhow::Result<()> {
    let stream = UnixStream::connect(&args.path)?;
    let mut link = Link::new(stream, args.mode, 3 * PEER_TIMEOUT)?;
    say_ready();
    loop {
        let frame = link.receive(3 * PEER_TIMEOUT)?;
        if frame.check()? == STOP {
            return Ok(());
        }
        link.send(&frame)?;
    }
}
