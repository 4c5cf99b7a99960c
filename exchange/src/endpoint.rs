//! One iceoryx2 node per process, with the rig's service names and the checks that the
//! segments belong to this rig's user.
use core::fmt::Debug;

use iceoryx2::node::{NodeCreationFailure, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use shm_schema::ServiceNames;

use crate::ExchangeError;

/// One process's attachment to a rig: an iceoryx2 node plus the rig's service names.
///
/// iceoryx2's own SIGINT/SIGTERM handling is disabled: the piezo-hil processes install
/// their own handlers, because a signal must drive the outputs safe, not just end a wait.
pub struct Endpoint {
    node: Node<ipc::Service>,
    names: ServiceNames,
}

impl Endpoint {
    /// Attaches to `rig` as `role` (the node name, e.g. `hil-daemon`). Resources left by
    /// dead processes of any rig are removed first, so a peer killed with SIGKILL does not
    /// block its successor.
    pub fn new(rig: &str, role: &str) -> Result<Self, ExchangeError> {
        let names = ServiceNames::new(rig)?;
        let node_err = |detail: String| ExchangeError::Node {
            node: role.to_owned(),
            detail,
        };
        let node_name: NodeName = role.try_into().map_err(|e| node_err(format!("{e:?}")))?;
        // iceoryx2 warns about its missing config file on every start; keep its log to
        // errors unless the user asks for more (IOX2_LOG_LEVEL).
        set_log_level_from_env_or(LogLevel::Error);
        // Before iceoryx2 meets a file another user planted under the rig's names (it
        // would only say "insufficient permissions").
        crate::ownership::check_rig_files(&names)?;
        remove_dead_nodes();
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| match e {
                NodeCreationFailure::InsufficientPermissions
                | NodeCreationFailure::InternalError => {
                    crate::ownership::permission_denied(&names, None)
                        .unwrap_or_else(|| node_err(format!("{e:?}")))
                }
                NodeCreationFailure::SystemCorrupted => node_err(format!("{e:?}")),
            })?;
        Ok(Self { node, names })
    }

    /// The rig's service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    pub(crate) fn pubsub<T: Debug + ZeroCopySend>(
        &self,
        service: &str,
        buffer: usize,
        max_publishers: usize,
        max_subscribers: usize,
    ) -> Result<PortFactory<ipc::Service, T, ()>, ExchangeError> {
        let name: ServiceName = service.try_into().map_err(|e| ExchangeError::Service {
            service: service.to_owned(),
            detail: format!("{e:?}"),
        })?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(buffer)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(max_publishers)
            .max_subscribers(max_subscribers)
            .open_or_create()
            .map_err(|e| open_error(&self.names, service, e))
    }
}

/// What iceoryx2 says when another user's files are in the way (permissions, or a
/// file it cannot read as a service's).
pub(crate) enum Refusal {
    Incompatible,
    Access,
    Other,
}

fn open_error(
    names: &ServiceNames,
    service: &str,
    e: PublishSubscribeOpenOrCreateError,
) -> ExchangeError {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    use PublishSubscribeOpenOrCreateError as E;
    let kind = match e {
        E::PublishSubscribeOpenError(
            O::IncompatibleTypes | O::IncompatibleMessagingPattern | O::IncompatibleAttributes,
        ) => Refusal::Incompatible,
        E::PublishSubscribeOpenError(
            O::InsufficientPermissions | O::InternalFailure | O::ServiceInCorruptedState,
        )
        | E::PublishSubscribeCreateError(
            C::InsufficientPermissions | C::InternalFailure | C::ServiceInCorruptedState,
        ) => Refusal::Access,
        _ => Refusal::Other,
    };
    refusal(names, service, kind, format!("{e:?}"))
}

pub(crate) fn refusal(
    names: &ServiceNames,
    service: &str,
    kind: Refusal,
    detail: String,
) -> ExchangeError {
    match kind {
        Refusal::Incompatible => ExchangeError::IncompatibleSchema {
            service: service.to_owned(),
            detail,
        },
        Refusal::Access => crate::ownership::permission_denied(names, Some(service))
            .unwrap_or_else(|| ExchangeError::Service {
                service: service.to_owned(),
                detail,
            }),
        Refusal::Other => ExchangeError::Service {
            service: service.to_owned(),
            detail,
        },
    }
}

/// Removes the shared-memory resources of nodes whose process is gone.
///
/// iceoryx2 0.9 cannot finish a node whose removal was cut short: its details are gone,
/// a port's tag is left in its directory, the directory cannot be removed, and the node
/// stays listed as dead for good. Every later listing pays for it (the I/O peer's daemon
/// watch lists ten times a second), so such a node's port tags, which name ports of a
/// process that is gone, are removed and the cleanup is tried again.
fn remove_dead_nodes() {
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            let again = view.clone();
            if view.try_remove_stale_resources().is_err()
                && again.details().is_none()
                && clear_port_tags(&again.id().to_string())
            {
                let _ = again.try_remove_stale_resources();
            }
        }
        CallbackProgression::Continue
    });
}

/// Removes the port tags from the directory of the dead node `id` (as iceoryx2 prints it,
/// hexadecimal) when they are all it holds; whether any were removed.
fn clear_port_tags(id: &str) -> bool {
    let Ok(value) = u128::from_str_radix(id, 16) else {
        return false;
    };
    let g = &Config::global_config().global;
    let lossy = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    let dir = std::path::PathBuf::from(lossy(g.node_dir().as_bytes())).join(value.to_string());
    let suffix = lossy(g.node.port_tag_suffix.as_bytes());
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return false;
    };
    let files: Vec<_> = entries.filter_map(Result::ok).map(|e| e.path()).collect();
    let all_tags = files.iter().all(|f| {
        f.is_file()
            && f.file_name()
                .is_some_and(|n| n.to_string_lossy().ends_with(&suffix))
    });
    if files.is_empty() || !all_tags {
        return false;
    }
    files.iter().all(|f| std::fs::remove_file(f).is_ok())
}

pub(crate) fn port_error(port: &'static str, service: String, e: impl Debug) -> ExchangeError {
    ExchangeError::Port {
        port,
        service,
        detail: format!("{e:?}"),
    }
}
