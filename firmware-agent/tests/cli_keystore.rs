//! `instructnav keystore create|enclave|governance` end to end, checked with the `openssl` tools
//! (no DDS here: the DDS Security tests over a network are `hil-tests/tests/ros2_security.rs`).
#![cfg(feature = "security")]

use std::path::Path;
use std::process::{Command, Output};

fn instructnav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_instructnav"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn verify_smime(doc: &Path, ca: &Path) -> String {
    let o = Command::new("openssl")
        .args(["smime", "-verify", "-in"])
        .arg(doc)
        .arg("-CAfile")
        .arg(ca)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}: {}",
        doc.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn keystore_commands_make_enclaves_that_openssl_verifies() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    let ks_s = ks.to_str().unwrap();
    let robot = "config/robots/turtlebot4.toml";
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(robot);
    let robot = robot.to_str().unwrap();
    ok(&instructnav(&["keystore", "create", ks_s]));
    // A second create must not overwrite the CA.
    let again = instructnav(&["keystore", "create", ks_s]);
    assert!(!again.status.success());

    let out = ok(&instructnav(&[
        "keystore",
        "--robot",
        robot,
        "enclave",
        ks_s,
        "/instructnav",
    ]));
    assert!(
        out.contains("ROS_SECURITY_ENCLAVE_OVERRIDE=/instructnav"),
        "{out}"
    );
    ok(&instructnav(&[
        "keystore",
        "--robot",
        robot,
        "enclave",
        ks_s,
        "/viewer",
        "--role",
        "robot",
        "--deny-publish",
        "/instructnav/instruction",
    ]));
    let ca = ks.join("public/permissions_ca.cert.pem");
    let node = verify_smime(&ks.join("enclaves/instructnav/permissions.p7s"), &ca);
    assert!(
        node.contains("CN=/instructnav") && node.contains("rt/cmd_vel"),
        "{node}"
    );
    let viewer = verify_smime(&ks.join("enclaves/viewer/permissions.p7s"), &ca);
    let published = |doc: &str| {
        let a = doc.find("<publish>").unwrap();
        let b = doc.find("</publish>").unwrap();
        doc[a..b].to_string()
    };
    assert!(published(&node).contains("rt/cmd_vel"), "{node}");
    let viewer_pub = published(&viewer);
    assert!(
        viewer_pub.contains("rt/odom") && !viewer_pub.contains("rt/instructnav/instruction"),
        "{viewer}"
    );

    // As `ros2 security create_keystore` leaves it: SROS2's governance, payloads protected.
    let gov = ks.join("enclaves/viewer/governance.p7s");
    let text = std::fs::read_to_string(&gov).unwrap();
    std::fs::write(
        &gov,
        text.replace(
            "<data_protection_kind>NONE<",
            "<data_protection_kind>ENCRYPT<",
        ),
    )
    .unwrap();
    let out = ok(&instructnav(&["keystore", "governance", ks_s]));
    assert!(out.contains("2 enclave(s)"), "{out}");
    let fixed = verify_smime(&gov, &ca);
    assert!(fixed.contains("<data_protection_kind>NONE<"), "{fixed}");

    // Not a keystore: the missing file is named.
    let o = instructnav(&["keystore", "enclave", tmp.path().to_str().unwrap(), "/x"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("public/ca.cert.pem"), "{err}");
}
