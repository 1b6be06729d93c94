//! The Zenoh session of a serving process: peer mode, explicit endpoints only, multicast
//! scouting off (nothing is announced or discovered on the network).

use zenoh::Config;

/// Where the session listens and what it connects to (`tcp/HOST:PORT` endpoints).
#[derive(Clone, Debug, Default)]
pub struct SessionOptions {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
}

/// The endpoint a process listens on when given neither `--listen` nor `--connect`.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

impl SessionOptions {
    /// The listen endpoints in effect: the given ones, or [`DEFAULT_LISTEN`] when neither
    /// listen nor connect endpoints are given.
    pub fn listen_endpoints(&self) -> Vec<String> {
        if self.listen.is_empty() && self.connect.is_empty() {
            vec![DEFAULT_LISTEN.to_string()]
        } else {
            self.listen.clone()
        }
    }
}

/// The Zenoh configuration of a session.
pub fn config(opts: &SessionOptions) -> Result<Config, String> {
    let mut c = Config::default();
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let set = |c: &mut Config, key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| format!("zenoh config `{key}` = {value}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "listen/endpoints", &list(&opts.listen_endpoints()))?;
    set(&mut c, "connect/endpoints", &list(&opts.connect))?;
    Ok(c)
}
