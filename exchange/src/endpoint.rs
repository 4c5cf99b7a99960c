//! One iceoryx2 node per process, with the rig's service names and the checks that the
//! segments belong to this rig's user.
use core::fmt::Debug;

use iceoryx2::node::NodeCreationFailure;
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
fn remove_dead_nodes() {
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

pub(crate) fn port_error(port: &'static str, service: String, e: impl Debug) -> ExchangeError {
    ExchangeError::Port {
        port,
        service,
        detail: format!("{e:?}"),
    }
}
