//! A DBoW2-style vocabulary: a tree of binary-descriptor clusters (hierarchical k-means with
//! k-means++ seeding, majority-bit centroids), TF-IDF word weights, and the L1 score between
//! bag-of-words vectors.

use serde::{Deserialize, Serialize};
use vision::{hamming, Descriptor};

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Node {
    descriptor: Descriptor,
    /// Indices of the children in `nodes`; empty for a leaf (a word).
    children: Vec<u32>,
    /// The word this leaf is (index into `idf`), `u32::MAX` for inner nodes.
    word: u32,
    depth: u8,
}

/// A tree of descriptor clusters whose leaves are the words, with each word's IDF weight.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Vocabulary {
    branching: u8,
    depth: u8,
    nodes: Vec<Node>,
    /// Inverse document frequency of each word, `ln(1 + N / n_i)` over the map's keyframes.
    idf: Vec<f32>,
}

/// A sparse bag-of-words vector: `(word, weight)` sorted by word, L1-normalised.
pub type BowVector = Vec<(u32, f32)>;

/// The deepest-but-`levels_up` node each descriptor fell into, for matching only descriptors that
/// share a node (DBoW2's direct index).
pub type NodeIds = Vec<u32>;

struct Lcg(u64);

impl Lcg {
    fn below(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) as usize) % n.max(1)
    }
}

fn majority(members: &[&Descriptor]) -> Descriptor {
    let mut counts = [0u32; 256];
    for d in members {
        for (byte, &b) in d.iter().enumerate() {
            for bit in 0..8 {
                counts[byte * 8 + bit] += ((b >> (7 - bit)) & 1) as u32;
            }
        }
    }
    let mut out = [0u8; 32];
    let half = members.len() as u32;
    for (i, &c) in counts.iter().enumerate() {
        if c * 2 > half {
            out[i / 8] |= 1 << (7 - i % 8);
        }
    }
    out
}

fn kmeans(data: &[&Descriptor], k: usize, rng: &mut Lcg) -> Vec<Vec<usize>> {
    if data.len() <= k {
        return (0..data.len()).map(|i| vec![i]).collect();
    }
    // k-means++ seeding.
    let mut centers: Vec<Descriptor> = vec![*data[rng.below(data.len())]];
    let mut dist: Vec<u64> = data
        .iter()
        .map(|d| (hamming(d, &centers[0]) as u64).pow(2))
        .collect();
    while centers.len() < k {
        let total: u64 = dist.iter().sum();
        if total == 0 {
            break;
        }
        let mut target = (rng.below(usize::MAX >> 1) as u64) % total;
        let mut pick = 0;
        for (i, &d) in dist.iter().enumerate() {
            if target < d {
                pick = i;
                break;
            }
            target -= d;
        }
        centers.push(*data[pick]);
        for (i, d) in data.iter().enumerate() {
            dist[i] = dist[i].min((hamming(d, &centers[centers.len() - 1]) as u64).pow(2));
        }
    }
    let mut assign = vec![usize::MAX; data.len()];
    for _ in 0..15 {
        let mut changed = false;
        for (i, d) in data.iter().enumerate() {
            let best = (0..centers.len())
                .min_by_key(|&c| hamming(d, &centers[c]))
                .unwrap_or(0);
            if assign[i] != best {
                assign[i] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        for (c, center) in centers.iter_mut().enumerate() {
            let members: Vec<&Descriptor> = data
                .iter()
                .zip(&assign)
                .filter(|(_, &a)| a == c)
                .map(|(d, _)| *d)
                .collect();
            if !members.is_empty() {
                *center = majority(&members);
            }
        }
    }
    let mut groups = vec![Vec::new(); centers.len()];
    for (i, &a) in assign.iter().enumerate() {
        groups[a].push(i);
    }
    groups.retain(|g| !g.is_empty());
    groups
}

impl Vocabulary {
    /// Fits a tree of `branching` children per node and `depth` levels to the descriptors.
    pub fn train(descriptors: &[Descriptor], branching: u8, depth: u8) -> Vocabulary {
        let mut voc = Vocabulary {
            branching,
            depth,
            nodes: Vec::new(),
            idf: Vec::new(),
        };
        voc.nodes.push(Node {
            descriptor: [0; 32],
            children: Vec::new(),
            word: u32::MAX,
            depth: 0,
        });
        let mut rng = Lcg(0x5eed);
        let all: Vec<&Descriptor> = descriptors.iter().collect();
        // Breadth-first: (node, its descriptors).
        let mut queue = std::collections::VecDeque::from([(0usize, all)]);
        while let Some((node, data)) = queue.pop_front() {
            let d = voc.nodes[node].depth;
            if d >= depth || data.len() <= 1 {
                continue;
            }
            for group in kmeans(&data, branching as usize, &mut rng) {
                let members: Vec<&Descriptor> = group.iter().map(|&i| data[i]).collect();
                let id = voc.nodes.len();
                voc.nodes.push(Node {
                    descriptor: majority(&members),
                    children: Vec::new(),
                    word: u32::MAX,
                    depth: d + 1,
                });
                voc.nodes[node].children.push(id as u32);
                queue.push_back((id, members));
            }
        }
        let mut words = 0u32;
        for n in &mut voc.nodes {
            if n.children.is_empty() {
                n.word = words;
                words += 1;
            }
        }
        voc.idf = vec![1.0; words as usize];
        voc
    }

    /// Number of words (leaves).
    pub fn words(&self) -> usize {
        self.idf.len()
    }

    /// Most children per node.
    pub fn branching(&self) -> u8 {
        self.branching
    }

    /// Most levels below the root (a leaf may stop sooner).
    pub fn depth(&self) -> u8 {
        self.depth
    }

    /// Sets each word's weight to `ln(1 + N / n_i)` from how many of the N documents contain it
    /// (smoothed, so a word in every keyframe, or a one-keyframe map, still counts).
    pub fn set_idf(&mut self, documents: &[Vec<u32>]) {
        let mut containing = vec![0u32; self.idf.len()];
        for doc in documents {
            let mut words = doc.clone();
            words.sort_unstable();
            words.dedup();
            for w in words {
                if let Some(c) = containing.get_mut(w as usize) {
                    *c += 1;
                }
            }
        }
        let n = documents.len().max(1) as f32;
        for (idf, &c) in self.idf.iter_mut().zip(&containing) {
            *idf = (1.0 + n / c.max(1) as f32).ln();
        }
    }

    /// The word a descriptor falls into and the node `levels_up` above that word's level.
    pub fn word_and_node(&self, d: &Descriptor, node_depth: u8) -> (u32, u32) {
        let mut node = 0usize;
        let mut at_depth = 0u32;
        while !self.nodes[node].children.is_empty() {
            let best = self.nodes[node]
                .children
                .iter()
                .min_by_key(|&&c| hamming(d, &self.nodes[c as usize].descriptor))
                .copied()
                .unwrap_or(0) as usize;
            node = best;
            if self.nodes[node].depth <= node_depth {
                at_depth = node as u32;
            }
        }
        (self.nodes[node].word, at_depth)
    }

    /// Words of a set of descriptors (for the IDF of documents).
    pub fn words_of(&self, descriptors: &[Descriptor]) -> Vec<u32> {
        descriptors
            .iter()
            .map(|d| self.word_and_node(d, 0).0)
            .collect()
    }

    /// The TF-IDF bag-of-words vector of an image's descriptors, and each descriptor's node at
    /// `node_depth`.
    pub fn transform(&self, descriptors: &[Descriptor], node_depth: u8) -> (BowVector, NodeIds) {
        let mut weights: std::collections::BTreeMap<u32, f32> = std::collections::BTreeMap::new();
        let mut nodes = Vec::with_capacity(descriptors.len());
        for d in descriptors {
            let (w, n) = self.word_and_node(d, node_depth);
            *weights.entry(w).or_default() += self.idf.get(w as usize).copied().unwrap_or(0.0);
            nodes.push(n);
        }
        let total: f32 = weights.values().sum();
        let bow = if total > 0.0 {
            weights
                .into_iter()
                .filter(|(_, v)| *v > 0.0)
                .map(|(w, v)| (w, v / total))
                .collect()
        } else {
            Vec::new()
        };
        (bow, nodes)
    }

    /// DBoW2's L1 score in [0, 1]: 1 for identical vectors.
    pub fn score(a: &BowVector, b: &BowVector) -> f32 {
        let (mut i, mut j, mut s) = (0, 0, 0.0f32);
        while i < a.len() && j < b.len() {
            match a[i].0.cmp(&b[j].0) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    let (x, y) = (a[i].1, b[j].1);
                    s += x.abs() + y.abs() - (x - y).abs();
                    i += 1;
                    j += 1;
                }
            }
        }
        s / 2.0
    }

    /// Checks the tree's internal references (a loaded file may be damaged).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.nodes.len() as u32;
        if n == 0 {
            return Err("vocabulary has no nodes".into());
        }
        for node in &self.nodes {
            if node.children.iter().any(|&c| c == 0 || c >= n) {
                return Err("vocabulary node refers to a missing child".into());
            }
            if node.children.is_empty() && node.word as usize >= self.idf.len() {
                return Err("vocabulary leaf refers to a missing word".into());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: u64) -> Vec<Descriptor> {
        let mut rng = Lcg(seed);
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.below(256) as u8))
            .collect()
    }

    #[test]
    fn similar_images_score_higher_than_different_ones() {
        let a = random(400, 1);
        let b = random(400, 2);
        let mut training = a.clone();
        training.extend(&b);
        let mut voc = Vocabulary::train(&training, 8, 3);
        assert!(voc.words() > 64, "{}", voc.words());
        voc.validate().unwrap();
        voc.set_idf(&[voc.words_of(&a), voc.words_of(&b)]);
        // `a` seen again with a few bits flipped in each descriptor.
        let noisy: Vec<Descriptor> = a
            .iter()
            .map(|d| {
                let mut e = *d;
                e[0] ^= 0b101;
                e[9] ^= 0x10;
                e
            })
            .collect();
        let (va, _) = voc.transform(&a, 1);
        let (vn, nodes) = voc.transform(&noisy, 1);
        let (vb, _) = voc.transform(&b, 1);
        assert_eq!(nodes.len(), noisy.len());
        let same = Vocabulary::score(&va, &vn);
        let other = Vocabulary::score(&va, &vb);
        assert!((Vocabulary::score(&va, &va) - 1.0).abs() < 1e-4);
        assert!(
            same > 0.4 && same > 3.0 * other,
            "same {same}, other {other}"
        );
    }
}
