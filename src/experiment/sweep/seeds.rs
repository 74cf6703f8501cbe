//! Seeds and shards: the run index that keys every random stream of a run ([`run_index`], the
//! derivation in the sweep module doc) and which runs a shard holds ([`Shard`]). Uses nothing
//! else of the sweep.

use serde_json::{Map, Value};

/// Format tag of `sweep.json`; also the domain separator of the run-index derivation.
pub const FORMAT: &str = crate::output::safety::SWEEP_FORMAT;

/// How run indices are derived (`[sweep] seeds = ...`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedMode {
    /// Independent streams per grid point (hash of the point's values and `k`); the default.
    Independent,
    /// Common random numbers: run index `k` at every grid point.
    Common,
}

/// Shard `index` of `count` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// 0-based shard number, `< count`.
    pub index: u64,
    /// Number of shards, `>= 1`.
    pub count: u64,
}

/// Why `--shard` or the scheduler's environment gives no shard ([`Shard::parse`],
/// [`Shard::from_env`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ShardError {
    /// `--shard` without a `/`.
    #[error("--shard {0}: expected I/N, e.g. 0/4")]
    NoSlash(String),
    /// `--shard` with an I that is not a number.
    #[error("--shard {0}: I is not a number")]
    BadIndex(String),
    /// `--shard` with an N that is not a number.
    #[error("--shard {0}: N is not a number")]
    BadCount(String),
    /// `--shard I/N` with I >= N or N = 0.
    #[error("--shard {0}: need 0 <= I < N")]
    OutOfRange(String),
    /// An environment variable that is not a non-negative integer.
    #[error("{name}={value} is not a non-negative integer")]
    NotANumber {
        /// The variable.
        name: String,
        /// Its value.
        value: String,
    },
    /// `SLURM_ARRAY_TASK_ID` without `SLURM_ARRAY_TASK_COUNT`.
    #[error("SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not")]
    SlurmNoCount,
    /// `SLURM_ARRAY_TASK_ID` not on the array's grid.
    #[error("SLURM_ARRAY_TASK_ID={id} is not in the array {min}+{step}k")]
    SlurmNotInArray {
        /// `SLURM_ARRAY_TASK_ID`.
        id: u64,
        /// `SLURM_ARRAY_TASK_MIN` (0 if unset).
        min: u64,
        /// `SLURM_ARRAY_TASK_STEP` (1 if unset).
        step: u64,
    },
    /// `SLURM_ARRAY_TASK_ID` beyond the array's count.
    #[error(
        "SLURM_ARRAY_TASK_ID={id} gives shard {shard}, not below SLURM_ARRAY_TASK_COUNT={count}"
    )]
    SlurmOutOfRange {
        /// `SLURM_ARRAY_TASK_ID`.
        id: u64,
        /// The shard it gives.
        shard: u64,
        /// `SLURM_ARRAY_TASK_COUNT`.
        count: u64,
    },
    /// `JOB_COMPLETION_INDEX` without `KAIROS_SHARD_COUNT`.
    #[error(
        "JOB_COMPLETION_INDEX is set (Kubernetes Indexed Job): set KAIROS_SHARD_COUNT to the Job's `completions`, or pass --shard I/N"
    )]
    IndexedJobNoCount,
    /// `JOB_COMPLETION_INDEX` not below `KAIROS_SHARD_COUNT`.
    #[error("JOB_COMPLETION_INDEX={index} is not below KAIROS_SHARD_COUNT={count}")]
    IndexedJobOutOfRange {
        /// `JOB_COMPLETION_INDEX`.
        index: u64,
        /// `KAIROS_SHARD_COUNT`.
        count: u64,
    },
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(s: &str) -> Result<Shard, ShardError> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| ShardError::NoSlash(s.to_string()))?;
        let index: u64 = i
            .trim()
            .parse()
            .map_err(|_| ShardError::BadIndex(s.to_string()))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| ShardError::BadCount(s.to_string()))?;
        if count == 0 || index >= count {
            return Err(ShardError::OutOfRange(s.to_string()));
        }
        Ok(Shard { index, count })
    }

    /// The shard given by a cluster scheduler's environment, if any: a Slurm job array
    /// (`SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_COUNT`, and `SLURM_ARRAY_TASK_MIN` /
    /// `SLURM_ARRAY_TASK_STEP` when the array does not start at 0 or has a step), else a
    /// Kubernetes Indexed Job (`JOB_COMPLETION_INDEX`, with the count in `KAIROS_SHARD_COUNT`).
    /// Returns the shard and the variable it came from.
    pub fn from_env(
        get: impl Fn(&str) -> Option<String>,
    ) -> Result<Option<(Shard, &'static str)>, ShardError> {
        let num = |name: &str| -> Result<Option<u64>, ShardError> {
            match get(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .map_err(|_| ShardError::NotANumber {
                        name: name.to_string(),
                        value: v,
                    }),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let count = num("SLURM_ARRAY_TASK_COUNT")?.ok_or(ShardError::SlurmNoCount)?;
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let rel = id
                .checked_sub(min)
                .filter(|r| r % step == 0)
                .map(|r| r / step)
                .ok_or(ShardError::SlurmNotInArray { id, min, step })?;
            if count == 0 || rel >= count {
                return Err(ShardError::SlurmOutOfRange {
                    id,
                    shard: rel,
                    count,
                });
            }
            return Ok(Some((Shard { index: rel, count }, "SLURM_ARRAY_TASK_ID")));
        }
        if let Some(index) = num("JOB_COMPLETION_INDEX")? {
            let count = num("KAIROS_SHARD_COUNT")?.ok_or(ShardError::IndexedJobNoCount)?;
            if count == 0 || index >= count {
                return Err(ShardError::IndexedJobOutOfRange { index, count });
            }
            return Ok(Some((Shard { index, count }, "JOB_COMPLETION_INDEX")));
        }
        Ok(None)
    }

    /// Whether global run number `run` belongs to this shard.
    pub fn contains(&self, run: u64) -> bool {
        run % self.count == self.index
    }
}

/// The point key hashed by [`run_index`]: `key=<compact JSON value>` lines, keys sorted.
pub fn point_key(grid: &Map<String, Value>) -> String {
    grid.iter()
        .map(|(k, v)| format!("{k}={}", serde_json::to_string(v).unwrap_or_default()))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The run index of replication `k` at the point with key `point_key` (module doc).
pub fn run_index(mode: SeedMode, point_key: &str, k: u64) -> u64 {
    match mode {
        SeedMode::Common => k,
        SeedMode::Independent => {
            use sha2::{Digest, Sha256};
            let mut h = Sha256::new();
            h.update(FORMAT.as_bytes());
            h.update([0u8]);
            h.update(point_key.as_bytes());
            h.update([0u8]);
            h.update(k.to_le_bytes());
            let d = h.finalize();
            let mut b = [0u8; 8];
            b.copy_from_slice(&d[..8]);
            u64::from_le_bytes(b)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn shards_partition_the_runs_and_read_scheduler_variables() {
        let shards: Vec<Shard> = (0..3).map(|i| Shard { index: i, count: 3 }).collect();
        for run in 0..100 {
            assert_eq!(shards.iter().filter(|s| s.contains(run)).count(), 1);
        }
        assert_eq!(Shard::parse("2/3"), Ok(Shard { index: 2, count: 3 }));
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("0/0").is_err());
        assert!(Shard::parse("x").is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(a, _)| *a == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_env(env(&[])), Ok(None));
        let slurm = Shard::from_env(env(&[
            ("SLURM_ARRAY_TASK_ID", "7"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ]));
        assert_eq!(
            slurm,
            Ok(Some((Shard { index: 3, count: 4 }, "SLURM_ARRAY_TASK_ID")))
        );
        assert!(Shard::from_env(env(&[("SLURM_ARRAY_TASK_ID", "1")])).is_err());
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "1")])).is_err());
        assert_eq!(
            Shard::from_env(env(&[
                ("JOB_COMPLETION_INDEX", "1"),
                ("KAIROS_SHARD_COUNT", "5")
            ])),
            Ok(Some((Shard { index: 1, count: 5 }, "JOB_COMPLETION_INDEX")))
        );
    }

    #[test]
    fn run_indices_depend_on_point_values_and_replication_only() {
        let mut p = Map::new();
        p.insert("network.loss".into(), json!(0.1));
        let key = point_key(&p);
        assert_eq!(key, "network.loss=0.1");
        let a = run_index(SeedMode::Independent, &key, 3);
        assert_eq!(a, run_index(SeedMode::Independent, &key, 3));
        assert_ne!(a, run_index(SeedMode::Independent, &key, 4));
        assert_ne!(a, run_index(SeedMode::Independent, "network.loss=0.3", 3));
        assert_eq!(run_index(SeedMode::Common, &key, 3), 3);
        // The derivation itself (module doc), recomputed here from its definition.
        use sha2::{Digest, Sha256};
        let d = Sha256::digest(b"kairos.sweep.v1\0network.loss=0.1\0\x03\0\0\0\0\0\0\0");
        assert_eq!(a, u64::from_le_bytes(d[..8].try_into().unwrap()));
    }
}
