//! An iceoryx2 node subscribed to every stage's `stats` topic: the launcher's, and a live
//! profiler's (which adds the stages' own drop counts to its report).

use std::time::Instant;

use iceoryx2::config::Config;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{Node, NodeBuilder, NodeName, ServiceName, SignalHandlingMode, ipc};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use sarex_ipc_types::{SampleHeader, StageStats};

struct Port {
    subscriber: Subscriber<ipc::Service, StageStats, SampleHeader>,
    _service: PortFactory<ipc::Service, StageStats, SampleHeader>,
}

/// The latest `StageStats` of every stage.
pub struct StatsMonitor {
    // Field order is drop order: ports before the node.
    ports: Vec<Option<Port>>,
    latest: Vec<Option<(StageStats, Instant)>>,
    headers: Vec<Option<SampleHeader>>,
    _node: Node<ipc::Service>,
}

impl StatsMonitor {
    /// A node called `node_name` under `config` subscribed to `"{stage}.stats"` for each
    /// stage name. A stage whose service cannot be opened is left out (its numbers show as
    /// `-`), with a warning.
    pub fn new(config: &Config, node_name: &str, stages: &[String]) -> Result<(Self, Vec<String>), String> {
        let name = NodeName::new(node_name).map_err(|e| format!("node name: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| format!("cannot create the launcher's iceoryx2 node: {e:?}"))?;
        let mut warnings = Vec::new();
        let ports = stages
            .iter()
            .map(|stage| match Self::subscribe(&node, stage) {
                Ok(port) => Some(port),
                Err(e) => {
                    warnings.push(format!("no stats for `{stage}`: {e}"));
                    None
                }
            })
            .collect();
        Ok((
            StatsMonitor {
                ports,
                latest: vec![None; stages.len()],
                headers: vec![None; stages.len()],
                _node: node,
            },
            warnings,
        ))
    }

    fn subscribe(node: &Node<ipc::Service>, stage: &str) -> Result<Port, String> {
        let service_name = format!("{stage}.{}", crate::kinds::STATS_OUTPUT);
        let name = ServiceName::new(&service_name).map_err(|e| format!("service name: {e:?}"))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<StageStats>()
            .user_header::<SampleHeader>()
            .open_or_create()
            .map_err(|e| format!("service `{service_name}`: {e:?}"))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| format!("subscriber of `{service_name}`: {e:?}"))?;
        Ok(Port {
            subscriber,
            _service: service,
        })
    }

    /// Takes every waiting sample; keeps the newest per stage.
    pub fn poll(&mut self) {
        let now = Instant::now();
        let newest = self.latest.iter_mut().zip(self.headers.iter_mut());
        for (port, (latest, header)) in self.ports.iter().zip(newest) {
            let Some(port) = port else { continue };
            while let Ok(Some(sample)) = port.subscriber.receive() {
                *latest = Some((*sample.payload(), now));
                *header = Some(*sample.user_header());
            }
        }
    }

    /// The newest stats of stage `index` and when they arrived.
    pub fn latest(&self, index: usize) -> Option<&(StageStats, Instant)> {
        self.latest.get(index).and_then(Option::as_ref)
    }

    /// The header of stage `index`'s newest stats sample (its sequence number, its times).
    pub fn latest_header(&self, index: usize) -> Option<&SampleHeader> {
        self.headers.get(index).and_then(Option::as_ref)
    }
}
