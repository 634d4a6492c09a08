//! `--foxglove HOST:PORT`, read by `omnirange run` (checked before the fleet starts) and by
//! `omnirange record`.

use anyhow::{Context, Result, bail};

/// HOST:PORT for the live view.
pub fn parse_host_port(spec: &str) -> Result<(String, u16)> {
    let (host, port) = spec
        .rsplit_once(':')
        .with_context(|| format!("--foxglove {spec}: expected HOST:PORT, e.g. 127.0.0.1:8765"))?;
    let port = port
        .parse()
        .with_context(|| format!("--foxglove {spec}: the port must be a number 0..65535"))?;
    if host.is_empty() {
        bail!("--foxglove {spec}: the host is missing (e.g. 127.0.0.1:{port})");
    }
    Ok((host.to_owned(), port))
}
