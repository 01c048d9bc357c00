//! `airswarm ros keystore ...`: SROS2 keystores, the same layout `ros2 security` writes.

use anyhow::Result;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RosToolArgs {
    #[command(subcommand)]
    command: RosCmd,
}

#[derive(Subcommand, Debug)]
enum RosCmd {
    /// SROS2 keystores: a CA, signed governance, and enclaves (docs/security.md).
    #[command(subcommand)]
    Keystore(KeystoreCmd),
}

#[derive(Subcommand, Debug)]
enum KeystoreCmd {
    /// Make a keystore as `ros2 security create_keystore DIR` does (keeps what is there).
    Create {
        dir: PathBuf,
        /// The domain its governance covers (default: ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        ros_domain: Option<u16>,
    },
    /// Make an enclave as `ros2 security create_enclave DIR NAME` does.
    Enclave {
        dir: PathBuf,
        /// Its name, an absolute namespace: /airswarm/station, /airswarm/worker, /lab/viewer.
        name: String,
        /// operator: every topic and service (sros2's default); observer: reads topics only,
        /// publishes no command and calls no service.
        #[arg(long, default_value = "operator")]
        role: ros::security::Role,
        /// The domain its permissions cover (default: ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        ros_domain: Option<u16>,
    },
    /// List a keystore's enclaves, each checked.
    List { dir: PathBuf },
}

fn domain_or_env(d: Option<u16>) -> Result<u16> {
    match (d, std::env::var("ROS_DOMAIN_ID")) {
        (Some(d), _) => Ok(d),
        (None, Ok(v)) => Ok(v.trim().parse()?),
        (None, Err(_)) => Ok(0),
    }
}

pub fn run(args: RosToolArgs) -> Result<()> {
    let RosCmd::Keystore(cmd) = args.command;
    match cmd {
        KeystoreCmd::Create { dir, ros_domain } => {
            let k = ros::security::Keystore::create(&dir, domain_or_env(ros_domain)?)?;
            println!("keystore {}", k.root().display());
        }
        KeystoreCmd::Enclave {
            dir,
            name,
            role,
            ros_domain,
        } => {
            let k = ros::security::Keystore::open(&dir)?;
            let e = k.create_enclave(&name, role, domain_or_env(ros_domain)?)?;
            e.check()?;
            println!("enclave {} ({role:?}) in {}", e.name, e.dir.display());
        }
        KeystoreCmd::List { dir } => {
            let k = ros::security::Keystore::open(&dir)?;
            for name in k.enclave_names() {
                match k.enclave(&name) {
                    Ok(_) => println!("{name}"),
                    Err(e) => println!("{name}: {e}"),
                }
            }
        }
    }
    Ok(())
}
