// fragflow's own bridge to RDKit, for what rdkit-sys 0.3 does not expose: per-atom perception, molecule
// assembly from fragments, Morgan bits, SVG depiction, descriptors and SMARTS matching. Only src/chem
// talks to RDKit.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <GraphMol/ROMol.h>

#include "rust/cxx.h"

namespace fragflow {

using RDKit::ROMol;

struct AtomInfo;
struct BondInfo;
enum class Descriptor : uint8_t;
struct MorganCount;
struct StereoAndRings;

// Silences RDKit's error/warning log on stderr; fragflow reports failures through its own typed errors.
void disable_rdkit_logging();

rust::Vec<AtomInfo> atoms(const ROMol &mol);
rust::Vec<BondInfo> bonds(const ROMol &mol);

// The fragments a tree is made of, parsed once and reused for every assembly.
class FragmentTemplates {
 public:
  std::vector<std::shared_ptr<ROMol>> mols;
};

std::unique_ptr<FragmentTemplates> new_fragment_templates();
// Adds one fragment (parsed and sanitised); throws with RDKit's message if it does not parse.
void push_fragment(FragmentTemplates &templates, rust::Str smiles);

// Combines `fragments` (indices into the templates) in order into one molecule, adds a single bond per
// (bond_begin[i], bond_end[i]) pair of global atom indices, removes one explicit H from each bond endpoint
// that has any, and sanitises. Throws with RDKit's message if sanitisation fails.
std::shared_ptr<ROMol> assemble(const FragmentTemplates &templates, rust::Slice<const uint32_t> fragments,
                                rust::Slice<const uint32_t> bond_begin, rust::Slice<const uint32_t> bond_end);

// Morgan (circular) fingerprint folded to n_bits, as 64-bit blocks (bit i is block i / 64, bit i % 64).
rust::Vec<uint64_t> morgan_bits(const ROMol &mol, uint32_t radius, uint32_t n_bits);

// An SVG picture of the molecule (2D coordinates computed by RDKit's depictor).
rust::Vec<uint8_t> mol_to_svg(const ROMol &mol, uint32_t width, uint32_t height);

// One of RDKit's descriptors as its Python function computes it by default: MolWt (calcAMW),
// MolLogP (Crippen, hydrogens included), TPSA (N and O only), NumHDonors, NumHAcceptors,
// NumRotatableBonds (the default definition) or RingCount.
double descriptor(const ROMol &mol, Descriptor which);

// NumRotatableBonds with the Strict definition (what QED counts).
uint32_t rotatable_bonds_strict(const ROMol &mol);

// The molecule without explicit hydrogen atoms (MolOps::removeHs with its defaults).
std::shared_ptr<ROMol> without_hs(const ROMol &mol);

// The unfolded Morgan count fingerprint of the given radius (GetMorganFingerprint's defaults:
// bond types, no chirality, no features), as (id, count) pairs in increasing id order.
rust::Vec<MorganCount> morgan_counts(const ROMol &mol, uint32_t radius);

// What the synthetic-accessibility score penalises: stereocentres, assigned or possible
// (FindMolChiralCenters(includeUnassigned=True), legacy perception, on a copy), spiro and bridgehead
// atoms, and rings of more than 8 atoms.
StereoAndRings stereo_and_rings(const ROMol &mol);
class SmartsQuery {
 public:
  std::unique_ptr<ROMol> mol;
};

// Parses a SMARTS pattern; throws if RDKit does not take it.
std::unique_ptr<SmartsQuery> parse_smarts(rust::Str smarts);
// Whether the molecule contains the pattern (HasSubstructMatch with its defaults: chirality ignored).
bool has_substructure(const ROMol &mol, const SmartsQuery &query);
// The number of its matches (len(GetSubstructMatches(query)): unique, at most 1000).
uint32_t count_matches(const ROMol &mol, const SmartsQuery &query);
// The size of the smallest set of smallest rings once the pattern's matches are deleted
// (len(GetSSSR(DeleteSubstructs(mol, query)))).
uint32_t rings_without(const ROMol &mol, const SmartsQuery &query);

}  // namespace fragflow
