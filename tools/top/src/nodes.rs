//! Which processes are alive in a domain, and whether they are a graph worth attaching to.
//!
//! An observer must not attach to a graph that is going away: after a run's supervisor left,
//! its services may still be stopping, and attaching to them would re-create the topics just
//! before the supervisor removes the domain's files. [`Lineage`] remembers the nodes of the
//! graph that ended, so only a node that was not part of it (the next run) attaches again.

use std::collections::BTreeSet;

use polyknee_runtime::ipc::Domain;

/// The observer's node name (other observers of the domain do not count as a graph).
pub const NODE_NAME: &str = "polyknee-top";

/// One live node of a domain.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct LiveNode {
    /// iceoryx2's unique node id (differs between two runs of the same service).
    pub id: String,
    /// The node's name (`polyknee-encoder`, ...).
    pub name: String,
}

/// The live nodes of `domain` other than observers (empty when the domain is idle).
pub fn graph_nodes(domain: &Domain) -> Vec<LiveNode> {
    let mut out: Vec<LiveNode> = domain
        .live_nodes()
        .into_iter()
        .filter(|(_, name)| name != NODE_NAME)
        .map(|(id, name)| LiveNode { id, name })
        .collect();
    out.sort();
    out
}

/// "attached; N node(s): encoder, motor, ..." (the `polyknee-` prefix left out).
pub fn attached_note(nodes: &[LiveNode]) -> String {
    let short: Vec<&str> = nodes
        .iter()
        .map(|n| n.name.strip_prefix("polyknee-").unwrap_or(&n.name))
        .collect();
    format!("attached; {} node(s): {}", nodes.len(), short.join(", "))
}

/// The nodes of the last graph that ended; a graph is new when it has a node not among them.
#[derive(Debug, Clone, Default)]
pub struct Lineage {
    ended: BTreeSet<String>,
}

impl Lineage {
    /// The graph of `nodes` ended (its supervisor left or no node is left).
    pub fn end(&mut self, nodes: &[LiveNode]) {
        self.ended.extend(nodes.iter().map(|n| n.id.clone()));
    }

    /// Whether to attach to `nodes`: some node alive and not part of the graph that ended.
    /// An idle domain forgets the old graph.
    pub fn should_attach(&mut self, nodes: &[LiveNode]) -> bool {
        if nodes.is_empty() {
            self.ended.clear();
            return false;
        }
        nodes.iter().any(|n| !self.ended.contains(&n.id))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(id: &str, name: &str) -> LiveNode {
        LiveNode {
            id: id.into(),
            name: name.into(),
        }
    }

    #[test]
    fn a_stopping_graph_is_not_attached_again_but_the_next_run_is() {
        let mut l = Lineage::default();
        let run1 = [
            node("1", "polyknee-supervisor"),
            node("2", "polyknee-encoder"),
        ];
        assert!(l.should_attach(&run1));
        l.end(&run1[..1]);
        // the supervisor left; the encoder, of the same graph, is still stopping
        assert!(
            l.should_attach(&run1[1..]),
            "not recorded as ended: attaches"
        );
        l.end(&run1);
        assert!(!l.should_attach(&run1[1..]));
        assert!(!l.should_attach(&run1));
        // the next run: a new supervisor while an old node lingers
        let run2 = [
            node("2", "polyknee-encoder"),
            node("3", "polyknee-supervisor"),
        ];
        assert!(l.should_attach(&run2));
        // an idle domain forgets
        assert!(!l.should_attach(&[]));
        assert!(l.should_attach(&run1));
        assert_eq!(
            attached_note(&run2),
            "attached; 2 node(s): encoder, supervisor"
        );
    }
}
