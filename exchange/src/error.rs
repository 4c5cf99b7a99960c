//! The exchange's error kinds, each naming the service concerned.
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
    /// A file of the rig was created by another user (who can thereby block the rig).
    #[error(
        "{path} is owned by user '{owner}' (uid {owner_uid}), not by the rig's user \
         '{rig_user}' (uid {rig_uid}): another user created a file of the rig's service \
         {service:?}, and iceoryx2 cannot use it. Remove it (as root) and run the rig's \
         units with their own /dev/shm and /tmp (see the deploy units)"
    )]
    Squatted {
        /// The file.
        path: String,
        /// Its owner's name.
        owner: String,
        /// Its owner's uid.
        owner_uid: u32,
        /// This process's user, the rig's.
        rig_user: String,
        /// Its uid.
        rig_uid: u32,
        /// The service the file belongs to.
        service: String,
    },
    /// The rig's files belong to another user.
    #[error(
        "permission denied: the rig runs as user '{rig_user}' (uid {rig_uid}), who owns \
         {path}; this process runs as '{user}'. Run it as the rig's user"
    )]
    PermissionDenied {
        /// The owner of the rig's files.
        rig_user: String,
        /// Its uid.
        rig_uid: u32,
        /// The file or directory found.
        path: String,
        /// This process's user.
        user: String,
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
