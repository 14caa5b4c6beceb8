//! Live ingest over iceoryx2 shared memory: `haulmon publish` (a log as a live stream) and `haulmon run`
//! (the daemon). The daemon feeds the replay's analyzers with the very same batches of [`StrutSample`], so
//! a live stream and a replay of the same log give the same alerts.
//!
//! Wire format (docs/LIVE.md has the byte layout for other languages):
//! - `{prefix}/{site}/samples`: publish-subscribe, payload a slice of [`StrutSample`] (type name
//!   `haulmon::StrutSample`), user header [`BatchHeader`] (`haulmon::BatchHeader`);
//! - `{prefix}/{site}/samples/wake`: event; a publisher notifies after each batch so the daemon sleeps in a
//!   WaitSet instead of polling;
//! - `{prefix}/{site}/progress`: publish-subscribe, payload [`Progress`] (`haulmon::Progress`): after each
//!   journal sync the daemon says how far it holds each publisher's stream on disk, so a publisher can
//!   forget what is safe, and asks for a resend of what a restart or a drop lost (docs/LIVE.md,
//!   "Delivery");
//! - `{prefix}/{site}/alerts`: publish-subscribe, payload a slice of bytes, one alerts.jsonl line each;
//! - `{prefix}/{site}/alerts/wake`: event, notified after each alert.

pub mod daemon;
pub mod journal;
pub mod metrics;
pub mod publish;
pub mod road_learning;
pub mod snapshot;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use haulmon_core::config::Config;
use haulmon_core::sample::StrutSample;

/// Sent with every batch. A publisher numbers its batches from 0 and counts the samples it sent before
/// each, so a subscriber can see exactly how many were lost to a full buffer or a restart in between.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct BatchHeader {
    /// Batch number of this publisher, from 0.
    pub seq: u64,
    /// Samples this publisher sent before this batch.
    pub samples_before: u64,
    /// Publisher's wall clock at send, ns since the Unix epoch (latency metrics only; analysis uses the
    /// samples' own times).
    pub sent_unix_ns: u64,
    /// The publisher's stable identity (`haulmon publish --publisher-id`), the same across its restarts
    /// and the daemon's; 0 for none, and the daemon then knows the publisher by its iceoryx2 port id,
    /// which is new with every publisher start.
    pub publisher_id: u64,
    /// The oldest batch this publisher still keeps for resending (its spool of unconfirmed batches), or
    /// `seq` itself when it keeps none before this one. The daemon asks for a resend of missing batches
    /// only when this says the publisher still has them; otherwise they are lost and counted as a gap.
    pub oldest_kept_seq: u64,
    /// Bit flags: [`END_OF_STREAM`]; the other bits are 0.
    pub flags: u64,
}

const _: () = assert!(std::mem::size_of::<BatchHeader>() == 48);

/// In [`BatchHeader::flags`]: this publisher's stream ends with this batch (the end of a log). The
/// daemon closes the open events of the trucks the stream carried, as a replay does at the end of its
/// input. A daemon that stops does not: the trucks have not stopped, and their events go on after the
/// restart.
pub const END_OF_STREAM: u64 = 1;

/// The key the daemon knows a publisher by: its stable id when it has one (the upper 64 bits zero),
/// otherwise its iceoryx2 port id.
pub fn publisher_key(port_id: u128, header: &BatchHeader) -> u128 {
    if header.publisher_id != 0 {
        header.publisher_id as u128
    } else {
        port_id
    }
}

/// A stable publisher id from a name (`--publisher-id`): a number is taken as it is, anything else is
/// hashed (FNV-1a, 64 bits), so "haul-gw-north" gives the same id on every host and start. Never 0.
pub fn stable_publisher_id(name: &str) -> u64 {
    if let Ok(n) = name.parse::<u64>() {
        if n != 0 {
            return n;
        }
    }
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h.max(1)
}

/// The daemon's receipt: every batch of this publisher before `next_seq`, and every sample before
/// `samples_through`, is in the journal and synced to disk (or was an empty batch, which holds nothing
/// to keep). A publisher may forget those batches. With `resend` = 1 the daemon also asks the publisher
/// to send again, in order, every batch it keeps from `next_seq` on: it refused a later batch because
/// these were missing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub struct Progress {
    /// The publisher's key ([`publisher_key`]), high and low 64 bits.
    pub publisher_hi: u64,
    pub publisher_lo: u64,
    pub samples_through: u64,
    pub next_seq: u64,
    pub resend: u64,
}

const _: () = assert!(std::mem::size_of::<Progress>() == 40);

impl Progress {
    pub fn publisher(&self) -> u128 {
        ((self.publisher_hi as u128) << 64) | self.publisher_lo as u128
    }
}

// SAFETY: both types (and `StrutSample`, whose impl sits beside it in haulmon-core) are `#[repr(C)]`, hold only plain numbers (no pointers, handles or padding that
// carries meaning), and their layouts are pinned by the size asserts; the type names are the cross-language
// identifiers documented in docs/LIVE.md.
unsafe impl ZeroCopySend for BatchHeader {
    unsafe fn type_name() -> &'static str {
        "haulmon::BatchHeader"
    }
}

unsafe impl ZeroCopySend for Progress {
    unsafe fn type_name() -> &'static str {
        "haulmon::Progress"
    }
}

/// The four service names of a site.
#[derive(Debug, Clone)]
pub struct ServiceNames {
    pub samples: String,
    pub samples_wake: String,
    pub progress: String,
    pub alerts: String,
    pub alerts_wake: String,
}

impl ServiceNames {
    /// `prefix` overrides `live.service_prefix` (`--service`).
    pub fn new(config: &Config, prefix: Option<&str>) -> ServiceNames {
        let base = format!(
            "{}/{}",
            prefix.unwrap_or(&config.live.service_prefix),
            config.site_id
        );
        ServiceNames {
            samples: format!("{base}/samples"),
            samples_wake: format!("{base}/samples/wake"),
            progress: format!("{base}/progress"),
            alerts: format!("{base}/alerts"),
            alerts_wake: format!("{base}/alerts/wake"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("{0}")]
    Io(String),
    #[error(transparent)]
    Log(#[from] haulmon_ingest::csv::LogError),
    #[error(transparent)]
    Engine(#[from] haulmon_engine::engine::EngineError),
    #[error(transparent)]
    RoadLearning(#[from] crate::road_learning::RoadLearningError),
    #[error("{0}")]
    State(String),
}

/// iceoryx2's errors are many types; the daemon only reports them.
pub fn ipc<E: std::fmt::Debug>(what: &str) -> impl Fn(E) -> LiveError + '_ {
    move |e| LiveError::Ipc(format!("{what}: {e:?}"))
}

pub type IpcSamplesService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [StrutSample],
    BatchHeader,
>;

/// A node with the configured iceoryx2 config (or its defaults).
pub fn node(config: &Config, name: &str) -> Result<Node<ipc::Service>, LiveError> {
    set_log_level_from_env_or(LogLevel::Error);
    let mut builder = NodeBuilder::new().name(&NodeName::new(name).map_err(ipc("node name"))?);
    let ice_config;
    if !config.live.iceoryx2_config.is_empty() {
        let path = FilePath::new(config.live.iceoryx2_config.as_bytes())
            .map_err(ipc("live.iceoryx2_config"))?;
        ice_config = iceoryx2::config::Config::from_file(&path).map_err(|e| {
            LiveError::Ipc(format!(
                "cannot load live.iceoryx2_config {}: {e:?}",
                config.live.iceoryx2_config
            ))
        })?;
        builder = builder.config(&ice_config);
    }
    builder.create::<ipc::Service>().map_err(ipc("create node"))
}

/// Open the samples service, creating it with the configured sizes if it does not exist yet. Publisher and
/// daemon ask for the same sizes, so whichever starts first creates it.
pub fn samples_service(
    node: &Node<ipc::Service>,
    config: &Config,
    names: &ServiceNames,
) -> Result<IpcSamplesService, LiveError> {
    let name = ServiceName::new(&names.samples).map_err(ipc("service name"))?;
    node.service_builder(&name)
        .publish_subscribe::<[StrutSample]>()
        .user_header::<BatchHeader>()
        // A full buffer makes the publisher wait (then drop, counted) rather than overwrite silently.
        .enable_safe_overflow(false)
        .subscriber_max_buffer_size(config.live.subscriber_buffer_batches)
        .max_publishers(config.live.max_publishers)
        .max_subscribers(4)
        .open_or_create()
        .map_err(ipc(&names.samples))
}

pub type IpcProgressService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Progress, ()>;

pub fn progress_service(
    node: &Node<ipc::Service>,
    names: &ServiceNames,
) -> Result<IpcProgressService, LiveError> {
    let name = ServiceName::new(&names.progress).map_err(ipc("service name"))?;
    node.service_builder(&name)
        .publish_subscribe::<Progress>()
        // Receipts only matter as the latest; old ones may be overwritten.
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(64)
        .max_publishers(2)
        .max_subscribers(64)
        .open_or_create()
        .map_err(ipc(&names.progress))
}

pub fn event_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, LiveError> {
    let sname = ServiceName::new(name).map_err(ipc("service name"))?;
    node.service_builder(&sname)
        .event()
        .open_or_create()
        .map_err(ipc(name))
}

/// Remove what crashed processes left behind (their ports, buffers, data segments). Returns how many dead
/// nodes were cleaned up.
pub fn clean_dead_nodes(node: &Node<ipc::Service>) -> u64 {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(node.config(), |state| {
        if let NodeState::Dead(view) = state {
            let id = format!("{:?}", view.id());
            match view.try_remove_stale_resources() {
                Ok(_) => {
                    cleaned += 1;
                    tracing::warn!(node = %id, "a dead iceoryx2 node (crashed process) was cleaned up");
                }
                Err(e) => tracing::debug!(node = %id, error = ?e, "dead node not cleaned yet"),
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// Wall clock in ns since the epoch, for latency figures only.
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_iceoryx2_config_loads() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../deploy/iceoryx2.toml");
        let c = iceoryx2::config::Config::from_file(&FilePath::new(path.as_bytes()).unwrap())
            .expect("deploy/iceoryx2.toml is a valid iceoryx2 0.10 config");
        assert_eq!(c.global.root_path().to_string(), "/run/iceoryx2/");
        assert_eq!(c.defaults.publish_subscribe.max_publishers, 16);
    }

    #[test]
    fn wire_types_have_the_documented_layout() {
        // docs/LIVE.md and tests/python/publish_strut_samples.py mirror these offsets.
        let s = std::mem::MaybeUninit::<StrutSample>::uninit();
        let base = s.as_ptr() as usize;
        // SAFETY: only field addresses are taken, nothing is read.
        let off = |p: *const u8| p as usize - base;
        unsafe {
            let p = s.as_ptr();
            assert_eq!(off(std::ptr::addr_of!((*p).time_ms).cast()), 0);
            assert_eq!(off(std::ptr::addr_of!((*p).pos_c).cast()), 32);
            assert_eq!(off(std::ptr::addr_of!((*p).strut_kpa).cast()), 40);
            assert_eq!(off(std::ptr::addr_of!((*p).speed_mps).cast()), 56);
            assert_eq!(off(std::ptr::addr_of!((*p).truck).cast()), 64);
            assert_eq!(off(std::ptr::addr_of!((*p).gear).cast()), 68);
            assert_eq!(off(std::ptr::addr_of!((*p)._reserved).cast()), 71);
        }
        assert_eq!(std::mem::align_of::<StrutSample>(), 8);
        assert_eq!(std::mem::size_of::<BatchHeader>(), 48);
        assert_eq!(std::mem::size_of::<Progress>(), 40);
        let p = Progress {
            publisher_hi: 1,
            publisher_lo: 2,
            ..Default::default()
        };
        assert_eq!(p.publisher(), (1u128 << 64) | 2);
    }

    #[test]
    fn stable_ids_are_stable_and_never_zero() {
        assert_eq!(stable_publisher_id("42"), 42);
        assert_eq!(stable_publisher_id("0"), stable_publisher_id("0"));
        assert_ne!(stable_publisher_id("0"), 0);
        // FNV-1a of "a", the published test vector.
        assert_eq!(stable_publisher_id("a"), 0xaf63_dc4c_8601_ec8c);
        assert_ne!(
            stable_publisher_id("gw-north"),
            stable_publisher_id("gw-south")
        );
        let h = BatchHeader {
            publisher_id: 7,
            ..Default::default()
        };
        assert_eq!(publisher_key(99 << 64, &h), 7);
        assert_eq!(publisher_key(99 << 64, &BatchHeader::default()), 99 << 64);
    }
}
