//! The two iceoryx2 transports of `sarex bench hop`: bare ports, and a sarex stage hop.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sarex_ipc_types::{Validate, loan_default};
use sarex_stage_runtime::{Flow, Input, Output, Runtime, RuntimeError, StageConfig, Stamp, monotonic_ns};

use super::{Blob, PEER_TIMEOUT, Peer, Recorder, STOP, Setup, ice, measurement_name, say_ready};
use crate::cli::{BenchPeerArgs, HopMode, HopTransport};

/// One side's bare ports: a publisher on `out`, a subscriber on `in`, and in event mode a
/// notifier and a listener on their `.event` services. No user header.
struct BarePorts<const N: usize> {
    publisher: Publisher<ipc::Service, Blob<N>, ()>,
    subscriber: Subscriber<ipc::Service, Blob<N>, ()>,
    events: Option<(Notifier<ipc::Service>, Listener<ipc::Service>)>,
    // Dropped last: the ports above belong to it.
    _node: Node<ipc::Service>,
}

impl<const N: usize> BarePorts<N> {
    fn open(prefix: &str, node: &str, out: &str, input: &str, mode: HopMode) -> anyhow::Result<BarePorts<N>> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes()).map_err(ice("prefix"))?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(node).map_err(ice("node name"))?)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(ice("node"))?;
        let pubsub = |name: &str| {
            node.service_builder(&ServiceName::new(name).map_err(ice("service name"))?)
                .publish_subscribe::<Blob<N>>()
                .open_or_create()
                .map_err(ice("publish-subscribe service"))
        };
        let event = |name: &str| {
            node.service_builder(&ServiceName::new(&format!("{name}.event")).map_err(ice("service name"))?)
                .event()
                .open_or_create()
                .map_err(ice("event service"))
        };
        let publisher = pubsub(out)?
            .publisher_builder()
            .create()
            .map_err(ice("publisher"))?;
        let subscriber = pubsub(input)?
            .subscriber_builder()
            .create()
            .map_err(ice("subscriber"))?;
        let events = match mode {
            HopMode::Busy => None,
            HopMode::Event => Some((
                event(out)?.notifier_builder().create().map_err(ice("notifier"))?,
                event(input)?
                    .listener_builder()
                    .create()
                    .map_err(ice("listener"))?,
            )),
        };
        Ok(BarePorts {
            publisher,
            subscriber,
            events,
            _node: node,
        })
    }

    /// Loans a sample in place, writes `sequence` at both ends, sends it and notifies.
    fn send(&self, sequence: u64) -> anyhow::Result<()> {
        let mut sample = loan_default(&self.publisher).map_err(ice("loan"))?;
        sample.payload_mut().fill(sequence);
        sample.send().map_err(ice("send"))?;
        if let Some((notifier, _)) = &self.events {
            notifier.notify().map_err(ice("notify"))?;
        }
        Ok(())
    }

    /// Waits (spinning, or on a WaitSet holding the listener) until a sample arrives or
    /// `timeout` passes; returns its sequence number after checking both ends.
    fn receive(
        &self,
        waitset: Option<&WaitSet<ipc::Service>>,
        timeout: Duration,
    ) -> anyhow::Result<Option<u64>> {
        let started = Instant::now();
        let mut spins = 0u32;
        loop {
            if let Some(sample) = self.subscriber.receive().map_err(ice("receive"))? {
                sample.payload().validate()?;
                return Ok(Some(sample.payload().sequence));
            }
            match (waitset, &self.events) {
                (Some(waitset), Some((_, listener))) => {
                    waitset
                        .wait_and_process_once_with_timeout(
                            |_| {
                                let _ = listener.try_wait(|_| {});
                                CallbackProgression::Continue
                            },
                            Duration::from_millis(100),
                        )
                        .map_err(ice("wait"))?;
                }
                _ => std::hint::spin_loop(),
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) && started.elapsed() > timeout {
                return Ok(None);
            }
        }
    }
}

/// The WaitSet of an event-driven side (none when busy-polling).
fn waitset(mode: HopMode) -> anyhow::Result<Option<WaitSet<ipc::Service>>> {
    Ok(match mode {
        HopMode::Busy => None,
        HopMode::Event => Some(
            WaitSetBuilder::new()
                .create::<ipc::Service>()
                .map_err(ice("waitset"))?,
        ),
    })
}

/// The measuring side of the bare transport.
pub fn bare_initiator<const N: usize>(size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    let ping = measurement_name("bare-ping", size, setup.mode);
    let pong = measurement_name("bare-pong", size, setup.mode);
    let ports = BarePorts::<N>::open(setup.prefix, &ping, &ping, &pong, setup.mode)?;
    let waitset = waitset(setup.mode)?;
    let _guard = match (&waitset, &ports.events) {
        (Some(w), Some((_, listener))) => Some(w.attach_notification(listener).map_err(ice("attach"))?),
        _ => None,
    };
    let mut peer = Peer::spawn(HopTransport::Bare, setup.mode, size, setup.prefix, setup.dir)?;
    peer.ready()?;
    let mut recorder = setup.rounds.recorder();
    for sequence in 0..setup.rounds.total() {
        let sent = Instant::now();
        ports.send(sequence)?;
        loop {
            match ports.receive(waitset.as_ref(), PEER_TIMEOUT)? {
                Some(echo) if echo == sequence => break,
                Some(_) => continue,
                None if peer.exited() => anyhow::bail!("the bench peer exited during the run"),
                None => anyhow::bail!("no echo of sample {sequence} within {PEER_TIMEOUT:?}"),
            }
        }
        recorder.record(sent.elapsed());
    }
    ports.send(STOP)?;
    peer.finish()?;
    Ok(recorder)
}

/// The echoing side of the bare transport.
pub fn bare_peer<const N: usize>(args: &BenchPeerArgs) -> anyhow::Result<()> {
    let ping = measurement_name("bare-ping", args.size, args.mode);
    let pong = measurement_name("bare-pong", args.size, args.mode);
    let ports = BarePorts::<N>::open(&args.prefix, &pong, &pong, &ping, args.mode)?;
    let waitset = waitset(args.mode)?;
    let _guard = match (&waitset, &ports.events) {
        (Some(w), Some((_, listener))) => Some(w.attach_notification(listener).map_err(ice("attach"))?),
        _ => None,
    };
    say_ready();
    loop {
        match ports.receive(waitset.as_ref(), 3 * PEER_TIMEOUT)? {
            Some(STOP) => return Ok(()),
            Some(sequence) => ports.send(sequence)?,
            None => anyhow::bail!(
                "no sample within {:?}: is `sarex bench hop` gone?",
                3 * PEER_TIMEOUT
            ),
        }
    }
}

fn stage(
    name: &str,
    index: u32,
    input: (&str, &str),
    setup: (&str, &std::path::Path, HopMode),
) -> StageConfig {
    let (prefix, dir, mode) = setup;
    let mut config = StageConfig::new(name, index, prefix, dir.to_path_buf()).with_input(input.0, input.1, 2);
    config.busy_poll = mode == HopMode::Busy;
    config
}

/// The stages' loop tick (how often an idle event-driven loop wakes anyway).
const TICK: Duration = Duration::from_millis(100);

/// The measuring side of a sarex stage hop: a source-like stage publishing `ping` and reading
/// the peer's `pong`, both inside [`Runtime::run`].
pub fn sarex_initiator<const N: usize>(size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    let a = measurement_name("hop-a", size, setup.mode);
    let b = measurement_name("hop-b", size, setup.mode);
    let pong = format!("{b}.pong");
    let mut rt = Runtime::new(stage(
        &a,
        0,
        ("pong", &pong),
        (setup.prefix, setup.dir, setup.mode),
    ))?;
    let mut output = Output::<Blob<N>>::create(&mut rt, "ping")?;
    let mut input = Input::<Blob<N>>::open(&mut rt, "pong")?;
    let mut peer = Peer::spawn(HopTransport::Sarex, setup.mode, size, setup.prefix, setup.dir)?;
    peer.ready()?;
    let total = setup.rounds.total();
    let mut recorder = setup.rounds.recorder();
    let mut next = 0u64;
    // The round trip runs from the ping's origin time (the clock read a source stage takes
    // anyway) to the echo's receive time (read by `Input::receive`): two clock reads per round
    // trip in the harness, as on the bare side, the runtime's own reads inside the interval.
    let mut outstanding: Option<(u64, u64)> = None;
    // (the timeout is checked every 1024 idle steps, as the bare side does: a clock read on
    // every spin would slow noticing the echo, which is what is being timed)
    let mut idle = 0u32;
    let mut send = |rt: &mut Runtime, sequence: u64| -> Result<u64, RuntimeError> {
        let origin_ns = monotonic_ns();
        let mut loaned = output.loan()?;
        loaned.payload_mut().fill(sequence);
        output.send(rt, &Stamp::origin(sequence, origin_ns), loaned)?;
        Ok(origin_ns)
    };
    rt.run(TICK, |rt| {
        while let Some(echo) = input.receive(rt)? {
            if let Some((sequence, sent_ns)) = outstanding
                && echo.payload().sequence == sequence
            {
                recorder.record(Duration::from_nanos(echo.receive_ns.saturating_sub(sent_ns)));
                outstanding = None;
            }
        }
        match outstanding {
            None if next == total => {
                send(rt, STOP)?;
                return Ok(Flow::Stop);
            }
            None => {
                let sent_ns = send(rt, next)?;
                outstanding = Some((next, sent_ns));
                next += 1;
            }
            Some((sequence, sent_ns)) => {
                idle = idle.wrapping_add(1);
                if idle.is_multiple_of(1024)
                    && monotonic_ns().saturating_sub(sent_ns) > PEER_TIMEOUT.as_nanos() as u64
                {
                    return Err(RuntimeError::Stage(format!(
                        "no echo of sample {sequence} within {PEER_TIMEOUT:?}"
                    )));
                }
            }
        }
        Ok(Flow::Continue)
    })?;
    anyhow::ensure!(
        rt.counters.malformed == 0,
        "{} malformed echoes",
        rt.counters.malformed
    );
    peer.finish()?;
    Ok(recorder)
}

/// The echoing side of a sarex stage hop: a stage that republishes every `ping` on `pong`,
/// stamped as any stage stamps a derived sample.
pub fn sarex_peer<const N: usize>(args: &BenchPeerArgs) -> anyhow::Result<()> {
    let a = measurement_name("hop-a", args.size, args.mode);
    let b = measurement_name("hop-b", args.size, args.mode);
    let ping = format!("{a}.ping");
    let mut rt = Runtime::new(stage(
        &b,
        1,
        ("ping", &ping),
        (&args.prefix, &args.path, args.mode),
    ))?;
    let mut input = Input::<Blob<N>>::open(&mut rt, "ping")?;
    let mut output = Output::<Blob<N>>::create(&mut rt, "pong")?;
    say_ready();
    // (the last ping's receive time, which the runtime reads anyway; checked every 1024 idle
    // steps, as the bare peer does)
    let mut last_seen_ns = monotonic_ns();
    let mut idle = 0u32;
    rt.run(TICK, |rt| {
        while let Some(ping) = input.receive(rt)? {
            let sequence = ping.payload().sequence;
            if sequence == STOP {
                return Ok(Flow::Stop);
            }
            let stamp = ping.stamp();
            let mut loaned = output.loan()?;
            loaned.payload_mut().fill(sequence);
            output.send(rt, &stamp, loaned)?;
            last_seen_ns = ping.receive_ns;
        }
        idle = idle.wrapping_add(1);
        if idle.is_multiple_of(1024)
            && monotonic_ns().saturating_sub(last_seen_ns) > (3 * PEER_TIMEOUT).as_nanos() as u64
        {
            return Err(RuntimeError::Stage(
                "no ping for 30 s: is `sarex bench hop` gone?".into(),
            ));
        }
        Ok(Flow::Continue)
    })?;
    Ok(())
}
