//! Clocks across hosts. Every time in a sample header is the publishing machine's monotonic
//! clock (ns). Two hosts on one machine (the same boot id) share that clock, so a bridged
//! sample's times are this host's as they are. For another machine the link estimates the
//! offset of its clock from this one's by round trips to its `clock` queryable (the least
//! round trip of [`ROUND_TRIPS`], NTP's estimate: the reply was taken halfway, within half
//! the round trip) and moves each bridged sample's times into this host's clock ([`shift`]).

use std::sync::Arc;
use std::time::Duration;

use sarex_ipc_types::SampleHeader;
use sarex_pipeline::launch::{LinkEvent, PeerClock};
use sarex_stage_runtime::monotonic_ns;
use zenoh::Wait;

use crate::Shared;

/// Round trips per offset estimate.
pub const ROUND_TRIPS: usize = 16;

/// This machine's boot id (`/proc/sys/kernel/random/boot_id`): the same on two hosts means the
/// same machine, hence the same monotonic clock. `SAREX_LINK_BOOT_ID` stands in for it (a test
/// of the offset estimate on one machine).
pub fn boot_id() -> String {
    if let Ok(id) = std::env::var("SAREX_LINK_BOOT_ID") {
        return sanitize(&id);
    }
    std::fs::read_to_string("/proc/sys/kernel/random/boot_id")
        .map(|id| sanitize(id.trim()))
        .unwrap_or_else(|_| "unknown".into())
}

/// (a boot id is part of a Zenoh key)
fn sanitize(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Moves every time of `header` by `-offset_ns` (the publishing clock minus this one): into
/// this host's clock.
pub fn shift(header: &mut SampleHeader, offset_ns: i64) {
    if offset_ns == 0 {
        return;
    }
    let moved = |t: u64| t.saturating_add_signed(-offset_ns);
    header.origin_ns = moved(header.origin_ns);
    let used = header.trace().len();
    for hop in &mut header.trace[..used] {
        hop.receive_ns = moved(hop.receive_ns);
        hop.start_ns = moved(hop.start_ns);
        hop.publish_ns = moved(hop.publish_ns);
    }
}

/// The offset from `(sent, their clock, received)` triples: the one with the least round trip,
/// as (offset = theirs − ours at the midpoint, round trip).
pub fn best_offset(samples: &[(u64, u64, u64)]) -> Option<(i64, u64)> {
    samples
        .iter()
        .filter(|(sent, _, received)| received >= sent)
        .min_by_key(|(sent, _, received)| received - sent)
        .map(|&(sent, theirs, received)| {
            let midpoint = sent / 2 + received / 2 + (sent % 2 + received % 2) / 2;
            (theirs as i64 - midpoint as i64, received - sent)
        })
}

/// Estimates host `name`'s clock offset on a thread of its own (a Zenoh callback must not
/// wait), and records and says it.
pub(crate) fn estimate_later(shared: Arc<Shared>, name: String) {
    let _ = std::thread::Builder::new()
        .name("link-clock".into())
        .spawn(move || {
            let Some(session) = shared.session.get() else { return };
            let key = format!("{}/clock/{name}", shared.namespace);
            let mut samples = Vec::with_capacity(ROUND_TRIPS);
            for _ in 0..ROUND_TRIPS {
                let sent = monotonic_ns();
                let Ok(replies) = session.get(&key).timeout(Duration::from_secs(1)).wait() else {
                    continue;
                };
                let Ok(reply) = replies.recv() else { continue };
                let received = monotonic_ns();
                if let Ok(sample) = reply.result() {
                    let bytes = sample.payload().to_bytes();
                    if let Ok(theirs) = <[u8; 8]>::try_from(&bytes[..]) {
                        samples.push((sent, u64::from_le_bytes(theirs), received));
                    }
                }
            }
            let Some((offset_ns, round_trip_ns)) = best_offset(&samples) else {
                let _ = shared.events.send(LinkEvent::Note(format!(
                    "host `{name}` is another machine and its clock did not answer: latencies across hosts are not comparable"
                )));
                return;
            };
            let mut peers = shared.peers.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(peer) = peers.iter_mut().find(|p| p.name == name) {
                peer.clock = Some(PeerClock {
                    host: name.clone(),
                    same_machine: false,
                    offset_ns,
                    round_trip_ns,
                });
            }
            drop(peers);
            let _ = shared.events.send(LinkEvent::Note(format!(
                "host `{name}` is another machine: its clock is {:+.3} ms from this one's (± {:.3} ms); its samples' times are moved into this host's clock",
                offset_ns as f64 / 1e6,
                round_trip_ns as f64 / 2e6
            )));
        });
}

/// The offset to apply to samples from host `name` (0 until estimated, and on one machine).
pub(crate) fn offset_of(shared: &Shared, name: &str) -> i64 {
    let peers = shared.peers.lock().unwrap_or_else(|e| e.into_inner());
    peers
        .iter()
        .find(|p| p.name == name)
        .and_then(|p| p.clock.as_ref())
        .map_or(0, |c| c.offset_ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarex_ipc_types::TraceHop;

    #[test]
    fn the_least_round_trip_gives_the_offset_at_its_midpoint() {
        // Their clock is ours + 1,000,000; the second exchange was the fastest.
        let truth = 1_000_000i64;
        let at = |ours: u64| (ours as i64 + truth) as u64;
        let samples = [
            (100, at(180), 300),       // reply taken late: round trip 200
            (1_000, at(1_020), 1_040), // round trip 40, reply at the midpoint
            (5_000, at(5_010), 5_090), // round trip 90
        ];
        assert_eq!(best_offset(&samples), Some((truth, 40)));
        assert_eq!(best_offset(&[]), None);
        // A reply that came back before it was sent (a clock going backwards) is not used.
        assert_eq!(best_offset(&[(10, 5, 9)]), None);
    }

    #[test]
    fn shifting_moves_every_used_time_and_nothing_else() {
        let mut header = SampleHeader {
            origin_ns: 10_000,
            hops: 1,
            ..SampleHeader::default()
        };
        header.trace[0] = TraceHop {
            stage: 2,
            _reserved: 0,
            receive_ns: 11_000,
            start_ns: 12_000,
            publish_ns: 13_000,
        };
        header.trace[1].publish_ns = 99;
        shift(&mut header, 1_000);
        assert_eq!(header.origin_ns, 9_000);
        assert_eq!(
            (
                header.trace[0].receive_ns,
                header.trace[0].start_ns,
                header.trace[0].publish_ns
            ),
            (10_000, 11_000, 12_000)
        );
        assert_eq!(header.trace[1].publish_ns, 99, "an unused hop is left alone");
        shift(&mut header, -500);
        assert_eq!(header.origin_ns, 9_500);
        shift(&mut header, i64::MAX);
        assert_eq!(header.origin_ns, 0, "saturates");
    }
}
