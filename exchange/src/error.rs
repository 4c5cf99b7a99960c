/// What can go wrong on the iceoryx2 side, with the service concerned.
#[derive(Debug, thiserror::Error)]
pub enum ExchangeError {
    /// The rig name is unusable.
    #[error(transparent)]
    Rig(#[from] shm_schema::BadRigName),
    /// The iceoryx2 node could not be created.
    #[error("cannot create the iceoryx2 node {node:?}: {detail}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A service exists with a payload type of another schema version.
    #[error(
        "service {service:?} exists with another payload type: the peer was built with \
         another schema version (this build: v{}) or another program uses the name; \
         rebuild both sides from one release ({detail})",
        shm_schema::SCHEMA_VERSION
    )]
    IncompatibleSchema {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A service could not be opened or created.
    #[error("cannot open or create service {service:?}: {detail}")]
    Service {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A port could not be created (for a single-writer service: someone already holds it).
    #[error("cannot create the {port} port of {service:?}: {detail}")]
    Port {
        /// Port kind.
        port: &'static str,
        /// Service name.
        service: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Sending failed.
    #[error("send on {service:?} failed: {detail}")]
    Send {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: &'static str,
    },
    /// Receiving failed.
    #[error("receive on {service:?} failed: {detail}")]
    Receive {
        /// Service name.
        service: &'static str,
        /// iceoryx2's error.
        detail: &'static str,
    },
}
