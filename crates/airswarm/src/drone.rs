//! `airswarm drone --config F ID WORDS...`: one SDK command to one drone of the config, and its
//! reply ([`station::sdk_command`]).

use anyhow::{bail, Result};

pub async fn run(config: &std::path::Path, id: &str, text: &str) -> Result<()> {
    let cfg = config::SwarmConfig::load(config)?;
    let sent = station::sdk_command(&cfg, id, text).await?;
    match sent.reply {
        Some(reply) => {
            println!("{reply}");
            eprintln!("({id}: {} answered in {:.1} ms)", sent.command, sent.ms);
            if !reply.is_success() && !matches!(reply, tello::Reply::Value(_)) {
                bail!("{id} refused {}: {reply}", sent.command);
            }
        }
        None => eprintln!("({id}: {} sent; the drone never answers it)", sent.command),
    }
    Ok(())
}
