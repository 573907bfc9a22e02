//! The EXR channels a run computes and writes, their names in each compositor layout, and the
//! encoding choices (miss value, compression, half floats) that change bytes but never a value.

use std::fmt;

/// One channel of the film.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Channel {
    /// Red.
    R,
    /// Green.
    G,
    /// Blue.
    B,
    /// Coverage: 1 where the pixel-centre ray hit a surface.
    A,
    /// Planar view depth `t/sinθ`.
    Z,
    /// The world normal's x (`N.X`).
    NormalX,
    /// The world normal's y (`N.Y`).
    NormalY,
    /// The world normal's z (`N.Z`).
    NormalZ,
    /// The hit instance's index (`id.instance`).
    InstanceId,
    /// The hit triangle's index in its mesh (`id.primitive`).
    PrimitiveId,
    /// Euclidean distance from the eye.
    Distance,
}

impl Channel {
    /// Every channel, in the film's order.
    pub const ALL: [Channel; 11] = [
        Channel::R,
        Channel::G,
        Channel::B,
        Channel::A,
        Channel::Z,
        Channel::NormalX,
        Channel::NormalY,
        Channel::NormalZ,
        Channel::InstanceId,
        Channel::PrimitiveId,
        Channel::Distance,
    ];

    /// The channel's name in `layout`.
    pub fn name(self, layout: Layout) -> &'static str {
        use Channel::*;
        match (layout, self) {
            (Layout::Blender, R) => "ViewLayer.Combined.R",
            (Layout::Blender, G) => "ViewLayer.Combined.G",
            (Layout::Blender, B) => "ViewLayer.Combined.B",
            (Layout::Blender, A) => "ViewLayer.Combined.A",
            (Layout::Blender, Z) => "ViewLayer.Depth.Z",
            (Layout::Blender, NormalX) => "ViewLayer.Normal.X",
            (Layout::Blender, NormalY) => "ViewLayer.Normal.Y",
            (Layout::Blender, NormalZ) => "ViewLayer.Normal.Z",
            (Layout::Blender, InstanceId) => "ViewLayer.InstanceID.X",
            (Layout::Blender, PrimitiveId) => "ViewLayer.PrimitiveID.X",
            (Layout::Blender, Distance) => "ViewLayer.Distance.Z",
            (Layout::Nuke, Z) => "depth.Z",
            (_, channel) => channel.plain_name(),
        }
    }

    /// The name in the plain layout, which is also the name `--channels` takes.
    pub fn plain_name(self) -> &'static str {
        use Channel::*;
        match self {
            R => "R",
            G => "G",
            B => "B",
            A => "A",
            Z => "Z",
            NormalX => "N.X",
            NormalY => "N.Y",
            NormalZ => "N.Z",
            InstanceId => "id.instance",
            PrimitiveId => "id.primitive",
            Distance => "distance",
        }
    }

    /// Whether `--half` stores the channel as a 16-bit float: colour, coverage and normals, never
    /// depth, distance or ids (a half's 11-bit significand is ~5 cm at 100 m).
    pub fn may_be_half(self) -> bool {
        use Channel::*;
        matches!(self, R | G | B | A | NormalX | NormalY | NormalZ)
    }

    const fn bit(self) -> u16 {
        1 << self as u16
    }
}

/// A set of channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ChannelSet(u16);

/// The names `--channels` takes beyond the single channels: groups.
const GROUPS: [(&str, &[Channel]); 2] = [
    ("N", &[Channel::NormalX, Channel::NormalY, Channel::NormalZ]),
    ("id", &[Channel::InstanceId, Channel::PrimitiveId]),
];

impl ChannelSet {
    /// No channel.
    pub const EMPTY: ChannelSet = ChannelSet(0);

    /// What a render writes unless told otherwise: every channel but `distance`.
    pub const DEFAULT: ChannelSet = ChannelSet((1 << 11) - 1 - Channel::Distance.bit());

    /// Every channel.
    pub const ALL: ChannelSet = ChannelSet((1 << 11) - 1);

    /// The set of `channels`.
    pub const fn of(channels: &[Channel]) -> Self {
        let mut bits = 0;
        let mut k = 0;
        while k < channels.len() {
            bits |= channels[k].bit();
            k += 1;
        }
        ChannelSet(bits)
    }

    /// Whether `channel` is in the set.
    pub fn contains(self, channel: Channel) -> bool {
        self.0 & channel.bit() != 0
    }

    /// Every channel of either set.
    pub fn union(self, other: ChannelSet) -> ChannelSet {
        ChannelSet(self.0 | other.0)
    }

    /// Whether the set has no channel.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The channels in the film's order.
    pub fn iter(self) -> impl Iterator<Item = Channel> {
        Channel::ALL.into_iter().filter(move |&c| self.contains(c))
    }

    /// Whether any colour channel is in the set (then shading, lights and samples are computed).
    pub fn has_color(self) -> bool {
        [Channel::R, Channel::G, Channel::B]
            .iter()
            .any(|&c| self.contains(c))
    }

    /// Whether the world normal is needed: for the normal channels, or to shade colour.
    pub fn needs_normal(self) -> bool {
        self.has_color()
            || [Channel::NormalX, Channel::NormalY, Channel::NormalZ]
                .iter()
                .any(|&c| self.contains(c))
    }

    /// Whether the set tells hits from misses by itself (A, Z, distance or an id); colour and
    /// normals alone do not (the environment colours a miss, and a normal may be zero).
    pub fn tells_coverage(self) -> bool {
        [
            Channel::A,
            Channel::Z,
            Channel::Distance,
            Channel::InstanceId,
            Channel::PrimitiveId,
        ]
        .iter()
        .any(|&c| self.contains(c))
    }

    /// Parses `--channels`: comma-separated plain names, `N` and `id` standing for their groups;
    /// an empty list or name, an unknown name, or a channel named twice is an error.
    pub fn parse(text: &str) -> Result<ChannelSet, String> {
        let accepted = || {
            let singles = Channel::ALL.iter().map(|c| c.plain_name());
            let groups = GROUPS.iter().map(|(name, _)| *name);
            singles.chain(groups).collect::<Vec<_>>().join(", ")
        };
        if text.trim().is_empty() {
            return Err(format!(
                "the channel list is empty; name some of: {}",
                accepted()
            ));
        }
        let mut set = ChannelSet::EMPTY;
        for name in text.split(',').map(str::trim) {
            let members: Vec<Channel> = match GROUPS.iter().find(|(group, _)| *group == name) {
                Some((_, members)) => members.to_vec(),
                None => Channel::ALL
                    .into_iter()
                    .filter(|c| c.plain_name() == name)
                    .collect(),
            };
            if members.is_empty() {
                let what = if name.is_empty() {
                    "an empty name".to_string()
                } else {
                    format!("unknown channel '{name}'")
                };
                return Err(format!(
                    "{what} in '{text}'; the channels are: {}",
                    accepted()
                ));
            }
            if let Some(again) = members.iter().find(|&&c| set.contains(c)) {
                return Err(format!("'{text}' names {} twice", again.plain_name()));
            }
            set = set.union(ChannelSet::of(&members));
        }
        Ok(set)
    }
}

impl fmt::Display for ChannelSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<&str> = self.iter().map(Channel::plain_name).collect();
        f.write_str(&names.join(","))
    }
}

/// Channel names for a compositor (`--layout`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Layout {
    /// R G B A Z N.X N.Y N.Z id.instance id.primitive distance.
    #[default]
    Plain,
    /// A Cycles multilayer EXR: ViewLayer.Combined.R/G/B/A, ViewLayer.Depth.Z,
    /// ViewLayer.Normal.X/Y/Z, ViewLayer.InstanceID.X, ViewLayer.PrimitiveID.X,
    /// ViewLayer.Distance.Z.
    Blender,
    /// Nuke: R G B A (rgba), depth.Z (ZDefocus's default), N.X N.Y N.Z, id.instance id.primitive,
    /// distance.
    Nuke,
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Layout::Plain => "plain",
            Layout::Blender => "blender",
            Layout::Nuke => "nuke",
        })
    }
}

/// Lossless EXR compression (`--compression`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Compression {
    /// Uncompressed: the largest.
    None,
    /// Run-length encoding of byte differences: about as fast to write as none, a third to a half
    /// of its size at 1080p (measured; the default).
    #[default]
    Rle,
    /// zlib over blocks of 16 scanlines.
    Zip,
    /// zlib over single scanlines.
    Zips,
    /// Wavelet and Huffman coding (ILM's default for photographs).
    Piz,
}

impl Compression {
    /// The exr crate's encoding: scanlines in increasing order (so that the file's bytes do not
    /// depend on which thread compressed which block).
    pub fn encoding(self) -> exr::image::Encoding {
        use exr::compression::Compression as C;
        let compression = match self {
            Compression::None => C::Uncompressed,
            Compression::Rle => C::RLE,
            Compression::Zip => C::ZIP16,
            Compression::Zips => C::ZIP1,
            Compression::Piz => C::PIZ,
        };
        exr::image::Encoding {
            compression,
            blocks: exr::image::Blocks::ScanLines,
            line_order: exr::meta::attribute::LineOrder::Increasing,
        }
    }
}

/// How an EXR is written: which channels under which names, what a miss holds, how it is stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExrOptions {
    /// The channels written (`--channels`).
    pub channels: ChannelSet,
    /// Their names (`--layout`).
    pub layout: Layout,
    /// What `Z` and `distance` hold where the ray missed (`+inf` by default; `A` still tells).
    pub miss_value: f32,
    /// The lossless compression (`--compression`).
    pub compression: Compression,
    /// Colour, coverage and normals as 16-bit floats.
    pub half: bool,
}

impl Default for ExrOptions {
    fn default() -> Self {
        Self {
            channels: ChannelSet::DEFAULT,
            layout: Layout::Plain,
            miss_value: f32::INFINITY,
            compression: Compression::Rle,
            half: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_parse_into_sets() {
        let z = ChannelSet::parse("Z").unwrap();
        assert_eq!(z.iter().collect::<Vec<_>>(), [Channel::Z]);
        let groups = ChannelSet::parse("Z, N,id").unwrap();
        assert_eq!(groups.to_string(), "Z,N.X,N.Y,N.Z,id.instance,id.primitive");
        assert_eq!(
            ChannelSet::parse("R,G,B,A,Z,N,id").unwrap(),
            ChannelSet::DEFAULT
        );
        assert!(ChannelSet::parse("distance").unwrap().tells_coverage());
        assert!(!ChannelSet::parse("R,N").unwrap().tells_coverage());
    }

    #[test]
    fn bad_lists_are_refused_with_the_accepted_names() {
        for (text, expected) in [
            ("", "empty"),
            (" ", "empty"),
            ("Z,", "an empty name"),
            ("Q", "unknown channel 'Q'"),
            ("z", "unknown channel 'z'"),
            ("Z,Z", "names Z twice"),
            ("N,N.Y", "names N.Y twice"),
            ("id.primitive,id", "names id.primitive twice"),
        ] {
            let message = ChannelSet::parse(text).unwrap_err();
            assert!(message.contains(expected), "{text:?}: {message}");
        }
        let message = ChannelSet::parse("Q").unwrap_err();
        assert!(message.contains("R, G, B, A, Z, N.X"), "{message}");
        assert!(message.contains("distance, N, id"), "{message}");
    }

    #[test]
    fn layouts_rename_only_and_keep_names_unique() {
        for layout in [Layout::Plain, Layout::Blender, Layout::Nuke] {
            let mut names: Vec<&str> = Channel::ALL.iter().map(|c| c.name(layout)).collect();
            names.sort();
            names.dedup();
            assert_eq!(names.len(), Channel::ALL.len(), "{layout}");
        }
        assert_eq!(Channel::Z.name(Layout::Blender), "ViewLayer.Depth.Z");
        assert_eq!(Channel::Z.name(Layout::Nuke), "depth.Z");
        assert_eq!(Channel::NormalY.name(Layout::Nuke), "N.Y");
    }
}
