//! The contenders: the index structures and the external `kiddo` peer, the query types
//! they answer, their builds and the per-query callbacks the measurement times.

use super::kiddo::KiddoPoints;
use super::streams::{SegmentLength, SegmentPacket, SegmentQuery};
use crate::error::{Error, Result};
use crate::index::BuildOptions;
use crate::index::{Index, IndexError, IndexKind, IndexStats, QueryCounts, Sphere, SphereIndex};
use crate::math::Vec3;
use serde::Serialize;
use std::fmt;
use std::time::Instant;

use super::report::{StructureInfo, median};

/// A row of the tables: one of the index structures or the external `kiddo` peer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(into = "String")]
pub enum Contender {
    /// A structure of [`Index`].
    Index(IndexKind),
    /// `kiddo`'s kd-tree over the centres (point queries only).
    Kiddo,
}

impl From<Contender> for String {
    fn from(c: Contender) -> String {
        c.to_string()
    }
}

impl fmt::Display for Contender {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Contender::Index(k) => f.write_str(k.name()),
            Contender::Kiddo => f.write_str("kiddo"),
        }
    }
}

/// The names `--index` accepts, for error messages.
pub const CONTENDER_NAMES: &str = "brute, kdtree, grid, bvh, hashtree, kiddo, all";

impl Contender {
    /// Every contender: the five structures and `kiddo`.
    pub fn all() -> Vec<Contender> {
        IndexKind::ALL
            .into_iter()
            .map(Contender::Index)
            .chain([Contender::Kiddo])
            .collect()
    }

    /// Parses a comma-separated list of names (`all` for every contender).
    ///
    /// # Errors
    /// [`Error::Argument`] naming the unknown entry and listing the legal names.
    pub fn parse_list(s: &str) -> Result<Vec<Contender>> {
        let bad = |found: &str| Error::Argument {
            arg: "--index".into(),
            expected: format!("a comma-separated list of {CONTENDER_NAMES}"),
            found: format!("`{found}`"),
        };
        let mut out = Vec::new();
        for tok in s.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            let add: Vec<Contender> = match tok {
                "all" => Contender::all(),
                "kiddo" => vec![Contender::Kiddo],
                other => IndexKind::parse_list(other)
                    .map_err(|_| bad(other))?
                    .into_iter()
                    .map(Contender::Index)
                    .collect(),
            };
            for c in add {
                if !out.contains(&c) {
                    out.push(c);
                }
            }
        }
        if out.is_empty() {
            return Err(bad(s));
        }
        Ok(out)
    }

    /// The default list: every structure and `kiddo`, with `brute` only when
    /// `spheres * queries <= 1e9` (beyond that the linear scan takes minutes).
    pub fn default_list(spheres: usize, queries: usize) -> Vec<Contender> {
        Contender::all()
            .into_iter()
            .filter(|c| {
                *c != Contender::Index(IndexKind::Brute) || spheres as f64 * queries as f64 <= 1e9
            })
            .collect()
    }

    /// True when the contender answers queries of type `q` (`kiddo`: points only).
    pub fn answers(self, q: QueryType) -> bool {
        !matches!(
            (self, q),
            (
                Contender::Kiddo,
                QueryType::Segment(_) | QueryType::Packet(_)
            )
        )
    }
}

/// The four query types of the tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(into = "String")]
pub enum QueryType {
    /// `covering` at the photon-like points.
    Point,
    /// `crossing` on the camera segments of one length.
    Segment(SegmentLength),
    /// `crossing_packet` on the same segments, 8 consecutive ones (tile order) per packet;
    /// one query is one packet.
    Packet(SegmentLength),
}

impl From<QueryType> for String {
    fn from(q: QueryType) -> String {
        q.to_string()
    }
}

impl fmt::Display for QueryType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QueryType::Point => f.write_str("point"),
            QueryType::Segment(l) => write!(f, "segment-{}", l.name()),
            QueryType::Packet(l) => write!(f, "packet-{}", l.name()),
        }
    }
}

impl QueryType {
    /// Point, then the three segment lengths.
    pub const ALL: [QueryType; 4] = [
        QueryType::Point,
        QueryType::Segment(SegmentLength::Short),
        QueryType::Segment(SegmentLength::Quarter),
        QueryType::Segment(SegmentLength::Whole),
    ];

    /// The packet queries of the three segment lengths.
    pub const PACKETS: [QueryType; 3] = [
        QueryType::Packet(SegmentLength::Short),
        QueryType::Packet(SegmentLength::Quarter),
        QueryType::Packet(SegmentLength::Whole),
    ];

    /// Every table of `hashbeam bench`: [`QueryType::ALL`], then [`QueryType::PACKETS`].
    pub fn tables() -> impl Iterator<Item = QueryType> {
        Self::ALL.into_iter().chain(Self::PACKETS)
    }

    /// The segment length of a segment or packet query.
    pub fn length(self) -> Option<SegmentLength> {
        match self {
            QueryType::Point => None,
            QueryType::Segment(l) | QueryType::Packet(l) => Some(l),
        }
    }
}

/// A built contender.
pub enum Built {
    /// An index structure.
    Index(Index),
    /// The `kiddo` peer.
    Kiddo(KiddoPoints),
}

/// Builds `c` `repeat` times in `pool`; the last build and every wall time (ms).
///
/// # Errors
/// The structure's build error (bad sphere data or build options).
pub fn build(
    c: Contender,
    spheres: &[Sphere],
    opts: &BuildOptions,
    repeat: usize,
    pool: &rayon::ThreadPool,
) -> std::result::Result<(Built, Vec<f64>), IndexError> {
    let mut times = Vec::new();
    let mut once = || -> std::result::Result<Built, IndexError> {
        let t0 = Instant::now();
        let b = pool.install(|| match c {
            Contender::Index(k) => Index::build(k, spheres, opts).map(Built::Index),
            Contender::Kiddo => KiddoPoints::build(spheres).map(Built::Kiddo),
        })?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        Ok(b)
    };
    let mut last = once()?;
    for _ in 1..repeat {
        // the previous build is dropped first: one copy of a structure in memory
        drop(last);
        last = once()?;
    }
    Ok((last, times))
}

/// What `b` reports about itself, with the wall times of its builds (ms) and its build
/// options in one line.
pub fn stats_info(c: Contender, b: &Built, builds_ms: Vec<f64>, options: String) -> StructureInfo {
    let build_ms = median(&builds_ms);
    match b {
        Built::Index(ix) => {
            let s: &IndexStats = ix.stats();
            StructureInfo {
                structure: c,
                build_ms,
                builds_ms,
                reported_build_ms: s.build_time.as_secs_f64() * 1e3,
                bytes: s.bytes,
                depth: s.depth,
                nodes: s.nodes,
                details: s
                    .details
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.clone()))
                    .collect(),
                options,
            }
        }
        Built::Kiddo(k) => StructureInfo {
            structure: c,
            build_ms,
            builds_ms,
            reported_build_ms: k.build_time().as_secs_f64() * 1e3,
            bytes: k.bytes(),
            depth: 0,
            nodes: 0,
            details: vec![(
                "bytes".into(),
                "lower bound: kiddo's leaf arena padding is not visible".into(),
            )],
            options,
        },
    }
}

/// One point query: `(spheres reported, checksum)`; the checksum folds every reported
/// index so that no work is optimised away.
#[inline(always)]
pub fn point_query(b: &Built, p: &Vec3) -> (u64, u64) {
    let (mut n, mut s) = (0u64, 0u64);
    let mut f = |i: u32| {
        n += 1;
        s = s.wrapping_add(i as u64);
    };
    match b {
        Built::Index(ix) => ix.covering(*p, &mut f),
        Built::Kiddo(k) => k.covering(*p, &mut f),
    }
    (n, s)
}

/// One segment query (nothing for `kiddo`, which answers none): `(spheres reported,
/// checksum)` with `t_proj` and `dist_sq` folded in.
#[inline(always)]
pub fn segment_query(b: &Built, q: &SegmentQuery) -> (u64, u64) {
    let (mut n, mut s) = (0u64, 0u64);
    if let Built::Index(ix) = b {
        ix.crossing(q.origin, q.dir, q.t_min, q.t_max, |h| {
            n += 1;
            s = s
                .wrapping_add(h.index as u64)
                .wrapping_add((h.t_proj.to_bits() ^ h.dist_sq.to_bits()) as u64);
        });
    }
    (n, s)
}

/// The counters of a counting pass over point queries.
pub fn count_points(b: &Built, qs: &[Vec3]) -> QueryCounts {
    let mut c = QueryCounts::default();
    for p in qs {
        match b {
            Built::Index(ix) => ix.covering_counted(*p, &mut c, |_| {}),
            Built::Kiddo(k) => k.covering_counted(*p, &mut c, |_| {}),
        }
    }
    c
}

/// One packet query (nothing for `kiddo`): `(spheres reported, checksum)`, the checksum
/// as [`segment_query`]'s.
#[inline(always)]
pub fn packet_query(b: &Built, q: &SegmentPacket) -> (u64, u64) {
    let (mut n, mut s) = (0u64, 0u64);
    if let Built::Index(ix) = b {
        ix.crossing_packet(q.rays(), |_, h| {
            n += 1;
            s = s
                .wrapping_add(h.index as u64)
                .wrapping_add((h.t_proj.to_bits() ^ h.dist_sq.to_bits()) as u64);
        });
    }
    (n, s)
}

/// The counters of a counting pass over packet queries.
pub fn count_packets(b: &Built, qs: &[SegmentPacket]) -> QueryCounts {
    let mut c = QueryCounts::default();
    if let Built::Index(ix) = b {
        for p in qs {
            ix.crossing_packet_counted(p.rays(), &mut c, |_, _| {});
        }
    }
    c
}

/// The counters of a counting pass over segment queries.
pub fn count_segments(b: &Built, qs: &[SegmentQuery]) -> QueryCounts {
    let mut c = QueryCounts::default();
    if let Built::Index(ix) = b {
        for s in qs {
            ix.crossing_counted(s.origin, s.dir, s.t_min, s.t_max, &mut c, |_| {});
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contender_lists() {
        assert_eq!(
            Contender::parse_list("kiddo, kdtree,kiddo").unwrap(),
            vec![Contender::Kiddo, Contender::Index(IndexKind::Kdtree)]
        );
        assert_eq!(Contender::parse_list("all").unwrap().len(), 6);
        let e = Contender::parse_list("kdtree,octree")
            .unwrap_err()
            .to_string();
        assert!(e.contains("octree") && e.contains(CONTENDER_NAMES), "{e}");
        assert!(Contender::parse_list(" , ").is_err());
        assert!(
            !Contender::default_list(1_000_000, 100_000)
                .contains(&Contender::Index(IndexKind::Brute))
        );
        assert!(
            Contender::default_list(20_000, 2_000).contains(&Contender::Index(IndexKind::Brute))
        );
        assert!(Contender::Kiddo.answers(QueryType::Point));
        assert!(!Contender::Kiddo.answers(QueryType::ALL[1]));
    }
}
