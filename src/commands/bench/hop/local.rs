//! `sarex bench hop`'s one-process measurement: the CPU work of one hop — a send and its
//! receive — through bare iceoryx2 ports and through sarex ports, with no second core
//! involved. It has neither the cross-core transfer nor the noise of the two-process rows, so
//! it shows what the sarex path itself adds.

use std::time::Instant;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sarex_ipc_types::{SampleHeader, Validate, loan_default};
use sarex_stage_runtime::{Input, Output, Runtime, StageConfig, Stamp, monotonic_ns, pubsub_service};

use super::{Blob, ice};

/// The smallest payload of the suite (64 bytes).
type Small = Blob<48>;

/// Nanoseconds per hop (one send and its receive) in one process.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct LocalHop {
    /// Bare ports on a service with iceoryx2's default settings, no user header.
    pub bare_ns: f64,
    /// Bare ports on a service with the settings sarex uses (history 1, queues of up to
    /// `max_buffer`, the 288-byte `SampleHeader` as user header, left at its default).
    pub bare_sarex_settings_ns: f64,
    /// `Output::loan`/`send` and `Input::receive` + `Received::stamp`: a stage's hop.
    pub sarex_ns: f64,
}

/// A publisher and a subscriber of one service, in this process.
struct Pair<H: std::fmt::Debug + Default + ZeroCopySend + 'static> {
    publisher: Publisher<ipc::Service, Small, H>,
    subscriber: Subscriber<ipc::Service, Small, H>,
}

impl<H: std::fmt::Debug + Default + ZeroCopySend + 'static> Pair<H> {
    /// `n` hops: loan in place, write both ends, send, receive, check.
    fn hops(&self, n: u64) -> anyhow::Result<()> {
        for i in 0..n {
            let mut sample = loan_default(&self.publisher).map_err(ice("loan"))?;
            sample.payload_mut().fill(i);
            sample.send().map_err(ice("send"))?;
            let received = self
                .subscriber
                .receive()
                .map_err(ice("receive"))?
                .ok_or_else(|| anyhow::anyhow!("a sample sent in this process was not received"))?;
            received.payload().validate()?;
            std::hint::black_box(received.payload().sequence);
        }
        Ok(())
    }
}

/// Times `n` hops of each kind, alternating, 5 times; the median of each.
pub fn measure(n: u64, prefix: &str, dir: &std::path::Path) -> anyhow::Result<LocalHop> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(ice("prefix"))?;
    let node = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .map_err(ice("node"))?;
    let service = node
        .service_builder(&ServiceName::new("local-hop-bare").map_err(ice("service name"))?)
        .publish_subscribe::<Small>()
        .open_or_create()
        .map_err(ice("service"))?;
    let bare = Pair {
        publisher: service.publisher_builder().create().map_err(ice("publisher"))?,
        subscriber: service.subscriber_builder().create().map_err(ice("subscriber"))?,
    };
    let service = pubsub_service::<Small>(&node, "local-hop-settings")?;
    let settings: Pair<SampleHeader> = Pair {
        publisher: service.publisher_builder().create().map_err(ice("publisher"))?,
        subscriber: service
            .subscriber_builder()
            .buffer_size(2)
            .create()
            .map_err(ice("subscriber"))?,
    };
    let mut stage =
        StageConfig::new("local-hop", 0, prefix, dir.to_path_buf()).with_input("in", "local-hop.out", 2);
    stage.busy_poll = true;
    let mut rt = Runtime::new(stage)?;
    let mut output = Output::<Small>::create(&mut rt, "out")?;
    let mut input = Input::<Small>::open(&mut rt, "in")?;
    let mut sarex = |n: u64| -> anyhow::Result<()> {
        let mut stamp = Stamp::origin(0, monotonic_ns());
        for i in 0..n {
            let mut loaned = output.loan()?;
            loaned.payload_mut().fill(i);
            output.send(&mut rt, &stamp, loaned)?;
            let received = input
                .receive(&mut rt)?
                .ok_or_else(|| anyhow::anyhow!("a sample sent in this process was not received"))?;
            stamp = received.stamp();
        }
        Ok(())
    };
    let per_hop = |started: Instant| started.elapsed().as_secs_f64() * 1e9 / n as f64;
    let mut runs: [Vec<f64>; 3] = Default::default();
    for _ in 0..5 {
        let started = Instant::now();
        bare.hops(n)?;
        runs[0].push(per_hop(started));
        let started = Instant::now();
        settings.hops(n)?;
        runs[1].push(per_hop(started));
        let started = Instant::now();
        sarex(n)?;
        runs[2].push(per_hop(started));
    }
    let [bare_ns, bare_sarex_settings_ns, sarex_ns] = runs.map(super::super::median);
    Ok(LocalHop {
        bare_ns,
        bare_sarex_settings_ns,
        sarex_ns,
    })
}
