//! Who owns the rig's iceoryx2 files. iceoryx2 names them deterministically from the
//! service names, and creates them 0600 for their creator, so another user can block a
//! rig by creating one of them first (`: > /dev/shm/iox2_<hash>.dynamic`); iceoryx2 then
//! reports only "insufficient permissions" or an internal failure. These checks find
//! the file and its owner, so the refusal names them.
//!
//! The names follow iceoryx2 0.9.3: a service's hash is the SHA-1 of its messaging
//! pattern's number followed by its name; its static config is
//! `<root>/services/iox2_<hash>.service`, its dynamic config the POSIX shared memory
//! object `iox2_<type hash>_<hash>.dynamic` (in `/dev/shm`; the type hash is of an
//! iceoryx2-internal type name, so it is matched, not computed), and every node shares
//! `/dev/shm/iox2_*.global_mgmt`. A test checks the names against the files iceoryx2
//! really creates.
use std::io::ErrorKind;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;
use iceoryx2_cal::hash::Hash;
use shm_schema::ServiceNames;

use crate::ExchangeError;

/// Where POSIX shared memory objects live on Linux.
const SHM_DIR: &str = "/dev/shm";

// iceoryx2's MessagingPattern numbers.
const PUBLISH_SUBSCRIBE: u32 = 0;
const REQUEST_RESPONSE: u32 = 2;

/// The files iceoryx2 keeps for one service.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceFiles {
    /// The service name.
    pub service: String,
    /// iceoryx2's hash of the service.
    pub hash: String,
    /// The static config (in iceoryx2's service directory).
    pub static_config: PathBuf,
    /// How the dynamic config's shared memory object ends (`_<hash>.dynamic`).
    pub dynamic_config_end: String,
}

impl ServiceFiles {
    /// The dynamic config objects of the service that exist in `/dev/shm`.
    pub fn dynamic_configs(&self) -> Vec<PathBuf> {
        let prefix = lossy(Config::global_config().global.prefix.as_bytes());
        let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
            return Vec::new();
        };
        dir.flatten()
            .filter(|e| {
                let n = e.file_name();
                let n = n.to_string_lossy();
                n.starts_with(&prefix) && n.ends_with(&self.dynamic_config_end)
            })
            .map(|e| e.path())
            .collect()
    }
}

fn lossy(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// iceoryx2's root directory (`/tmp/iceoryx2/` by default).
pub fn iceoryx2_root() -> PathBuf {
    PathBuf::from(lossy(Config::global_config().global.root_path().as_bytes()))
}

fn service_hash(pattern: u32, name: &str) -> String {
    let v =
        iceoryx2_cal::hash::recommended::Recommended::new(format!("{pattern}{name}").as_bytes())
            .value();
    String::from(v)
}

/// The files of every service of `names`.
pub fn rig_files(names: &ServiceNames) -> Vec<ServiceFiles> {
    let g = &Config::global_config().global;
    let prefix = lossy(g.prefix.as_bytes());
    let service_dir = PathBuf::from(lossy(g.service_dir().as_bytes()));
    let static_suffix = lossy(g.service.static_config_storage_suffix.as_bytes());
    let dynamic_suffix = lossy(g.service.dynamic_config_storage_suffix.as_bytes());
    [
        (PUBLISH_SUBSCRIBE, names.downlink()),
        (PUBLISH_SUBSCRIBE, names.uplink()),
        (PUBLISH_SUBSCRIBE, names.telemetry()),
        (REQUEST_RESPONSE, names.control()),
    ]
    .into_iter()
    .map(|(pattern, service)| {
        let hash = service_hash(pattern, &service);
        ServiceFiles {
            static_config: service_dir.join(format!("{prefix}{hash}{static_suffix}")),
            dynamic_config_end: format!("_{hash}{dynamic_suffix}"),
            hash,
            service,
        }
    })
    .collect()
}

/// The name of user `uid`, or `uid N` where it has none.
pub fn user_name(uid: u32) -> String {
    match nix::unistd::User::from_uid(nix::unistd::Uid::from_raw(uid)) {
        Ok(Some(u)) => u.name,
        _ => format!("uid {uid}"),
    }
}

fn me() -> u32 {
    nix::unistd::geteuid().as_raw()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Owner {
    Absent,
    Uid(u32),
    // The directory is closed to us: someone else's.
    Unknown,
}

fn owner(p: &Path) -> Owner {
    match std::fs::symlink_metadata(p) {
        Ok(m) => Owner::Uid(m.uid()),
        Err(e) if e.kind() == ErrorKind::NotFound => Owner::Absent,
        Err(_) => Owner::Unknown,
    }
}

fn squatted(path: &Path, owner_uid: u32, service: &str) -> ExchangeError {
    let rig_uid = me();
    ExchangeError::Squatted {
        path: path.display().to_string(),
        owner: user_name(owner_uid),
        owner_uid,
        rig_user: user_name(rig_uid),
        rig_uid,
        service: service.to_owned(),
    }
}

/// Before opening the rig's services: refuses when a file of the rig was made by
/// another user than the service's creator (or, for a service not created yet, than
/// this process's user). A rig that another user runs consistently is not refused here:
/// opening it fails with a permission error that [`permission_denied`] explains.
pub fn check_rig_files(names: &ServiceNames) -> Result<(), ExchangeError> {
    let mine = me();
    for f in rig_files(names) {
        let creator = match owner(&f.static_config) {
            Owner::Uid(u) => u,
            Owner::Absent => mine,
            Owner::Unknown => continue,
        };
        for d in f.dynamic_configs() {
            if let Owner::Uid(u) = owner(&d) {
                if u != creator {
                    return Err(squatted(&d, u, &f.service));
                }
            }
        }
    }
    // Shared by every node: whoever made iceoryx2's root directory made it.
    let root_owner = match owner(&iceoryx2_root()) {
        Owner::Uid(u) => u,
        Owner::Absent => mine,
        Owner::Unknown => return Ok(()),
    };
    if let Ok(dir) = std::fs::read_dir(SHM_DIR) {
        let prefix = lossy(Config::global_config().global.prefix.as_bytes());
        let suffix = lossy(
            Config::global_config()
                .global
                .node
                .global_mgmt_suffix
                .as_bytes(),
        );
        for e in dir.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(&prefix) && name.ends_with(&suffix) {
                if let Ok(m) = e.metadata() {
                    if m.uid() != root_owner {
                        return Err(squatted(&e.path(), m.uid(), "iceoryx2 node management"));
                    }
                }
            }
        }
    }
    Ok(())
}

/// After iceoryx2 refused access (a permission error or an internal failure): if the
/// rig's files belong to another user, the error that says so; `None` otherwise.
pub fn permission_denied(names: &ServiceNames, service: Option<&str>) -> Option<ExchangeError> {
    if let Err(e) = check_rig_files(names) {
        return Some(e);
    }
    let mine = me();
    let root = iceoryx2_root();
    let service_dir = PathBuf::from(lossy(
        Config::global_config().global.service_dir().as_bytes(),
    ));
    let mut candidates: Vec<PathBuf> = rig_files(names)
        .into_iter()
        .filter(|f| service.is_none_or(|s| s == f.service))
        .flat_map(|f| {
            let mut v = f.dynamic_configs();
            v.insert(0, f.static_config);
            v
        })
        .collect();
    candidates.push(service_dir);
    candidates.push(root);
    candidates.into_iter().find_map(|p| match owner(&p) {
        Owner::Uid(u) if u != mine => Some(ExchangeError::PermissionDenied {
            rig_user: user_name(u),
            rig_uid: u,
            path: p.display().to_string(),
            user: user_name(mine),
        }),
        _ => None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DaemonLink, Endpoint};

    #[test]
    fn the_computed_names_are_the_files_iceoryx2_creates() {
        let rig = format!("t-own-names-{}", std::process::id());
        let names = ServiceNames::new(&rig).unwrap();
        let files = rig_files(&names);
        let ep = Endpoint::new(&rig, "test-daemon").unwrap();
        let _link = DaemonLink::open_daemon(&ep).unwrap();
        let list = |d: &str| {
            std::fs::read_dir(d)
                .map(|r| r.flatten().map(|e| e.file_name()).collect::<Vec<_>>())
                .unwrap_or_default()
        };
        for f in files.iter().take(2) {
            assert!(
                f.static_config.exists(),
                "{f:?}\n{:?}\n{:?}",
                list("/tmp/iceoryx2/services"),
                list(SHM_DIR)
            );
            assert_eq!(f.dynamic_configs().len(), 1, "{f:?}\n{:?}", list(SHM_DIR));
        }
        let _c = crate::ControlServer::open(&ep).unwrap();
        assert!(files[3].static_config.exists(), "{:?}", files[3]);
        assert_eq!(files[3].dynamic_configs().len(), 1, "{:?}", files[3]);
        check_rig_files(&names).unwrap();
    }
}
