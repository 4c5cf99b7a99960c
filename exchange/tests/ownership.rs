//! A second user against the rig: a file planted under the rig's names is refused with
//! the file and its owner named, and a user connecting to a rig that runs as another
//! user is told who runs it. The second user is a throwaway system account made with
//! `useradd` when missing (the tests run as root in CI); where that is impossible the
//! tests say SKIPPED loudly, and fail instead under `HIL_REQUIRE_ALL=1`.
use std::os::unix::process::CommandExt;
use std::process::Command;

use hil_exchange::ownership::rig_files;
use hil_exchange::{DaemonLink, Endpoint, IoLink};
use shm_schema::ServiceNames;

const SECOND_USER: &str = "hil-squatter";
const CONNECT_RIG: &str = "HIL_OWNERSHIP_CONNECT_RIG";

fn skip(why: &str) {
    if std::env::var("HIL_REQUIRE_ALL").as_deref() == Ok("1") {
        panic!("cannot run with a second user ({why}) and HIL_REQUIRE_ALL=1 is set");
    }
    println!(
        "SKIPPED: {why}: the second-user test did not run (set HIL_REQUIRE_ALL=1 to fail instead)"
    );
    eprintln!("SKIPPED: {why}");
}

/// The second user's uid and gid, creating the account if needed.
fn second_user() -> Option<(u32, u32)> {
    if !nix::unistd::geteuid().is_root() {
        skip("not root: cannot act as a second user");
        return None;
    }
    // One useradd at a time: two at once (this file's tests run in parallel) each wrote
    // /etc/passwd from their own reading of it, and the account a test made was gone,
    // its uid reused, by the time it named the planted file's owner.
    static MAKING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _one = MAKING.lock().unwrap_or_else(|e| e.into_inner());
    let lookup = || nix::unistd::User::from_name(SECOND_USER).ok().flatten();
    if lookup().is_none() {
        let made = Command::new("useradd")
            .args([
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
                SECOND_USER,
            ])
            .status();
        if lookup().is_none() {
            skip(&format!("useradd {SECOND_USER} failed ({made:?})"));
            return None;
        }
    }
    let u = lookup()?;
    Some((u.uid.as_raw(), u.gid.as_raw()))
}

fn rig(tag: &str) -> String {
    format!("t-own-{tag}-{}", std::process::id())
}

#[test]
fn a_file_planted_by_another_user_is_refused_naming_the_file_and_its_owner() {
    let Some((uid, gid)) = second_user() else {
        return;
    };
    // The name iceoryx2 would give the downlink's dynamic config: the type-hash part is
    // read off a rig made for the purpose.
    let type_part = {
        let probe = rig("probe");
        let ep = Endpoint::new(&probe, "test-daemon").unwrap();
        let _link = DaemonLink::open_daemon(&ep).unwrap();
        let f = &rig_files(&ServiceNames::new(&probe).unwrap())[0];
        let d = f.dynamic_configs();
        assert_eq!(d.len(), 1, "{f:?}: {d:?}");
        let name = d[0].file_name().unwrap().to_string_lossy().into_owned();
        name.strip_suffix(&f.dynamic_config_end).unwrap().to_owned()
    };
    let rig = rig("squat");
    let names = ServiceNames::new(&rig).unwrap();
    let target = &rig_files(&names)[0];
    let planted =
        std::path::Path::new("/dev/shm").join(format!("{type_part}{}", target.dynamic_config_end));
    // As the second user: `: > /dev/shm/iox2_<hash>.dynamic`.
    let made = Command::new("sh")
        .arg("-c")
        .arg(": > \"$0\"")
        .arg(&planted)
        .uid(uid)
        .gid(gid)
        .status()
        .unwrap();
    assert!(made.success(), "planting {}: {made:?}", planted.display());
    let r = Endpoint::new(&rig, "test-daemon").and_then(|ep| DaemonLink::open_daemon(&ep));
    let _ = std::fs::remove_file(&planted);
    let e = r
        .err()
        .expect("the rig must refuse a planted file")
        .to_string();
    println!("{e}");
    let me = hil_exchange::ownership::user_name(nix::unistd::geteuid().as_raw());
    assert!(e.contains(&planted.display().to_string()), "{e}");
    assert!(
        e.contains(&format!(
            "is owned by user '{SECOND_USER}' (uid {uid}), not by the rig's user '{me}'"
        )),
        "{e}"
    );
}

#[test]
fn another_user_connecting_is_told_which_user_runs_the_rig() {
    let Some((uid, gid)) = second_user() else {
        return;
    };
    let rig = rig("foreign");
    let ep = Endpoint::new(&rig, "test-daemon").unwrap();
    let _daemon = DaemonLink::open_daemon(&ep).unwrap();
    let me = hil_exchange::ownership::user_name(nix::unistd::geteuid().as_raw());
    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "connect_as_this_processs_user",
            "--include-ignored",
            "--nocapture",
        ])
        .env(CONNECT_RIG, &rig)
        .uid(uid)
        .gid(gid)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with("CONNECT: "))
        .unwrap_or_else(|| panic!("the child did not report: {text}"));
    assert!(
        line.contains(&format!("permission denied: the rig runs as user '{me}'")),
        "{line}"
    );
    assert!(
        line.contains(&format!("this process runs as '{SECOND_USER}'")),
        "{line}"
    );
}

/// The child half of the test above, run by it as the second user; alone it only
/// prints that it has nothing to do.
#[test]
#[ignore = "run by another_user_connecting_is_told_which_user_runs_the_rig"]
fn connect_as_this_processs_user() {
    let Ok(rig) = std::env::var(CONNECT_RIG) else {
        println!("{CONNECT_RIG} is not set: nothing to do");
        return;
    };
    let r = Endpoint::new(&rig, "intruder").and_then(|ep| IoLink::open_io(&ep).map(|_| ()));
    match r {
        Ok(()) => println!("CONNECT: connected"),
        Err(e) => println!("CONNECT: {e}"),
    }
}
