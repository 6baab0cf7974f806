//! `instructnav keystore create|enclave`: an SROS2-style keystore for DDS Security
//! (`io::ros2::keystore`), its enclaves' permissions derived from the robot file's topics.

use anyhow::Result;
use clap::{Subcommand, ValueEnum};
use instructnav_agent::config::AgentConfig;
use std::path::PathBuf;

/// Which side of the agent node an enclave is for.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum RoleArg {
    /// The agent node (`instructnav run`): subscribes its inputs, publishes cmd_vel and its outputs.
    Node,
    /// The robot around it: publishes the node's inputs (sensors, the instruction) and reads its
    /// outputs.
    Robot,
    /// Only what every node needs (the ROS 2 graph); add topics with --publish / --subscribe.
    Bare,
}

#[derive(Subcommand)]
pub enum KeystoreCmd {
    /// Makes a keystore: a CA (identity and permissions) and the signed domain governance.
    Create {
        keystore: PathBuf,
        /// Days the CA is valid.
        #[arg(long, default_value_t = 3650)]
        days: u32,
    },
    /// Re-signs the domain governance with instructnav's and copies it into every enclave: for a
    /// keystore made by `ros2 security create_keystore`, whose default governance RustDDS cannot
    /// use (docs/deploy-turtlebot4.md, "DDS Security").
    Governance { keystore: PathBuf },
    /// Makes (or replaces) an enclave: key, certificate (CN = the enclave) and signed permissions.
    Enclave {
        keystore: PathBuf,
        /// The enclave's path, e.g. /instructnav (the node's default, `[ros.security] enclave`).
        name: String,
        #[arg(long, value_enum, default_value = "node")]
        role: RoleArg,
        /// More topics it may publish (ROS 2 names; relative ones under the robot file's namespace).
        #[arg(long)]
        publish: Vec<String>,
        /// More topics it may subscribe to.
        #[arg(long)]
        subscribe: Vec<String>,
        /// Topics it may NOT publish although its role would (e.g. the instruction for a viewer).
        #[arg(long)]
        deny_publish: Vec<String>,
        /// Days the certificate and permissions are valid.
        #[arg(long, default_value_t = 3650)]
        days: u32,
    },
}

#[cfg(feature = "security")]
pub fn keystore_cmd(cfg: &AgentConfig, what: &KeystoreCmd) -> Result<()> {
    use instructnav_agent::io::ros::permissions::{Grant, Role};
    use instructnav_agent::io::ros2::keystore::Keystore;
    match what {
        KeystoreCmd::Create { keystore, days } => {
            Keystore::create(keystore, *days)?;
            println!(
                "keystore {}: CA and governance written; add enclaves with `instructnav keystore enclave {} /instructnav`",
                keystore.display(),
                keystore.display()
            );
        }
        KeystoreCmd::Governance { keystore } => {
            let updated = Keystore::open(keystore)?.write_governance()?;
            println!(
                "keystore {}: governance re-signed, copied into {} enclave(s):",
                keystore.display(),
                updated.len()
            );
            for dir in updated {
                println!("  {}", dir.display());
            }
            println!("restart every participant (ROS 2 nodes included) so they load it");
        }
        KeystoreCmd::Enclave {
            keystore,
            name,
            role,
            publish,
            subscribe,
            deny_publish,
            days,
        } => {
            let ks = Keystore::open(keystore)?;
            let role = match role {
                RoleArg::Node => Role::Node,
                RoleArg::Robot => Role::Robot,
                RoleArg::Bare => Role::Bare,
            };
            let r = &cfg.ros;
            let mut grant = Grant::for_role(role, name, r);
            for t in publish {
                grant.allow_publish(&r.resolve(t));
            }
            for t in subscribe {
                grant.allow_subscribe(&r.resolve(t));
            }
            for t in deny_publish {
                grant.deny_publish(&r.resolve(t));
            }
            let dir = ks.create_enclave(&grant, *days)?;
            println!(
                "enclave {name}: {} (publish {} topics, subscribe {})",
                dir.display(),
                grant.publish.len(),
                grant.subscribe.len()
            );
            println!(
                "run with: ROS_SECURITY_ENABLE=true ROS_SECURITY_KEYSTORE={} ROS_SECURITY_ENCLAVE_OVERRIDE={name}",
                keystore.display()
            );
        }
    }
    Ok(())
}

#[cfg(not(feature = "security"))]
pub fn keystore_cmd(_cfg: &AgentConfig, _what: &KeystoreCmd) -> Result<()> {
    anyhow::bail!("this build has no DDS Security: build with `--features security`")
}
