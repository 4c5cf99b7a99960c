//! Watches whether the daemon's iceoryx2 node is alive, from a thread of its own: listing
//! nodes reads the file system, which has no place in the cycle. The cycle reads one
//! atomic flag.
use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use shm_schema::{Downlink, ServiceNames};

/// The watcher thread's handle; the thread ends when this is dropped.
pub struct DaemonWatch {
    dead: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl DaemonWatch {
    /// Starts polling every `every` whether some live node publishes the rig's downlink.
    /// The flag is set when the publishers seen before are all gone or dead, and cleared
    /// when a live one appears (a restarted daemon).
    pub fn start(rig: &str, every: Duration) -> Result<Self, String> {
        let names = ServiceNames::new(rig).map_err(|e| e.to_string())?;
        let dead = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let (d, s) = (dead.clone(), stop.clone());
        let service = names.downlink();
        let handle = std::thread::Builder::new()
            .name("hil-daq-peer".into())
            .spawn(move || watch(&service, every, &d, &s))
            .map_err(|e| e.to_string())?;
        Ok(Self {
            dead,
            stop,
            handle: Some(handle),
        })
    }

    /// The flag the driver reads.
    pub fn flag(&self) -> Arc<AtomicBool> {
        self.dead.clone()
    }
}

impl Drop for DaemonWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn watch(service: &str, every: Duration, dead: &AtomicBool, stop: &AtomicBool) {
    // Spawned after the driver took SCHED_FIFO, which a thread inherits: file-system
    // listings at real-time priority would compete with the cycle for its core.
    let _ = hil_rt::set_current_thread_fifo(None);
    let Ok(node) = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
    else {
        eprintln!("hil-daq: cannot create the peer-watch node; only the cycle watchdog guards the outputs");
        return;
    };
    let Ok(name) = ServiceName::new(service) else {
        return;
    };
    let mut factory = None;
    let mut seen_alive = false;
    let mut strikes = 0u32;
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(every);
        if factory.is_none() {
            factory = node
                .service_builder(&name)
                .publish_subscribe::<Downlink>()
                .open()
                .ok();
        }
        let Some(f) = &factory else { continue };
        let mut publishers = HashSet::new();
        f.dynamic_config().list_publishers(|p| {
            publishers.insert(p.node_id);
            CallbackProgression::Continue
        });
        // Dead means seen dead (or gone), twice running: a listing that fails or races a
        // node's creation elsewhere must not trip the watchdog under a live daemon.
        let mut alive = false;
        let mut dead_seen = 0usize;
        // Each node listed costs reading and parsing its details: stop at the first live
        // publisher, which is all the answer needs.
        let listed = Node::<ipc::Service>::list(Config::global_config(), |state| {
            match &state {
                NodeState::Alive(view) if publishers.contains(view.id()) => {
                    alive = true;
                    return CallbackProgression::Stop;
                }
                NodeState::Dead(view) if publishers.contains(view.id()) => dead_seen += 1,
                _ => {}
            }
            CallbackProgression::Continue
        });
        let gone =
            listed.is_ok() && !alive && (publishers.is_empty() || dead_seen == publishers.len());
        if alive {
            seen_alive = true;
            strikes = 0;
            dead.store(false, Ordering::Relaxed);
        } else if seen_alive && gone {
            strikes += 1;
            if strikes >= 2 {
                dead.store(true, Ordering::Relaxed);
            }
        } else {
            strikes = 0;
        }
    }
}
