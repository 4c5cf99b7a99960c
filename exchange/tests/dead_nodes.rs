//! A node whose removal was cut short (its details gone, a port's tag left in its
//! directory) is removed when the next endpoint opens, instead of staying listed as dead
//! for good and costing every node listing on the machine from then on.
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};

use hil_exchange::Endpoint;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

const CHILD: &str = "HIL_DEAD_NODE_CHILD";

/// The dead node `id` (as iceoryx2 prints it), if it is still listed.
fn listed(id: &str) -> bool {
    let mut found = false;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if state.node_id().to_string() == id {
            found = true;
        }
        CallbackProgression::Continue
    })
    .expect("listing nodes");
    found
}

fn node_dir(id: &str) -> PathBuf {
    let g = &Config::global_config().global;
    let value = u128::from_str_radix(id, 16).expect("a hexadecimal node id");
    PathBuf::from(String::from_utf8_lossy(g.node_dir().as_bytes()).as_ref()).join(value.to_string())
}

#[test]
fn a_half_removed_dead_node_is_removed() {
    if let Ok(service) = std::env::var(CHILD) {
        // The child: a node with a publisher, then wait to be killed.
        let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
        let name: ServiceName = service.as_str().try_into().unwrap();
        let svc = node
            .service_builder(&name)
            .publish_subscribe::<u64>()
            .open_or_create()
            .unwrap();
        let _publisher = svc.publisher_builder().create().unwrap();
        println!("node {}", node.id());
        std::thread::sleep(std::time::Duration::from_secs(60));
        return;
    }
    let service = format!("piezo-hil-test/dead-node-{}", std::process::id());
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "a_half_removed_dead_node_is_removed",
            "--nocapture",
        ])
        .env(CHILD, &service)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut id = None;
    for line in BufReader::new(child.stdout.take().unwrap()).lines() {
        if let Some(rest) = line.unwrap().strip_prefix("node ") {
            id = Some(rest.trim().to_owned());
            break;
        }
    }
    let id = id.expect("the child printed its node id");
    child.kill().unwrap();
    child.wait().unwrap();
    // What an interrupted removal leaves: the node's directory holds nothing but its
    // ports' tags.
    let dir = node_dir(&id);
    let mut tags = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.to_string_lossy().ends_with(".port_tag") {
            tags += 1;
        } else {
            std::fs::remove_file(&path).unwrap();
        }
    }
    assert!(
        tags > 0,
        "the killed child's node has no port tag in {dir:?}"
    );
    assert!(listed(&id), "the half-removed node is not listed");
    // iceoryx2 alone cannot remove it.
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            if view.id().to_string() == id {
                assert!(view.try_remove_stale_resources().is_err());
            }
        }
        CallbackProgression::Continue
    })
    .unwrap();
    assert!(listed(&id));
    let _ep = Endpoint::new(&format!("t-dead-{}", std::process::id()), "test").unwrap();
    assert!(!listed(&id), "the half-removed node {id} is still listed");
    assert!(!dir.exists(), "{dir:?} is left");
}
