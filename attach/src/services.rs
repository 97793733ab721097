//! The services of a run's data topics, held by the launcher for the whole run.

use iceoryx2::node::Node;
use iceoryx2::prelude::ipc;
use sarex_pipeline::{RunHooks, RunManifest};
use sarex_record::codec::{PayloadVisitor, Recordable, visit_type};
use sarex_stage_runtime::RuntimeError;

/// Launcher hooks that create every data topic's services before the first stage starts and
/// hold them until the last has stopped (see [`sarex_stage_runtime::topic_services`]): a
/// stage killed during its start-up then never leaves a half-created service behind that its
/// restart could not open. A topic of a type sarex does not know is left to its stages.
#[derive(Default)]
pub struct ServiceHold {
    // Field order is drop order: the services before their node.
    held: Vec<Box<dyn std::any::Any>>,
    node: Option<Node<ipc::Service>>,
}

/// Opens one topic's services as the payload type the visit names.
struct Hold<'a> {
    node: &'a Node<ipc::Service>,
    topic: &'a str,
}

impl PayloadVisitor for Hold<'_> {
    type Output = Result<Box<dyn std::any::Any>, RuntimeError>;
    fn visit<P: Recordable>(self) -> Self::Output {
        let services = sarex_stage_runtime::topic_services::<P>(self.node, self.topic)?;
        Ok(Box::new(services))
    }
}

impl RunHooks for ServiceHold {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let node = sarex_stage_runtime::run_node(&run.prefix, "sarex-services").map_err(|e| e.to_string())?;
        for topic in &run.topics {
            let hold = Hold {
                node: &node,
                topic: &topic.topic,
            };
            if let Some(services) = visit_type(&topic.type_name, hold) {
                let services = services.map_err(|e| format!("services of `{}`: {e}", topic.topic))?;
                self.held.push(services);
            }
        }
        self.node = Some(node);
        Ok(())
    }

    fn after_stages(&mut self) {
        self.held.clear();
        self.node = None;
    }
}
