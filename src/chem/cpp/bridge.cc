#include "fragflow/src/chem/cpp/bridge.h"

#include <DataStructs/ExplicitBitVect.h>
#include <GraphMol/ChemTransforms/ChemTransforms.h>
#include <GraphMol/Descriptors/Crippen.h>
#include <GraphMol/Descriptors/Lipinski.h>
#include <GraphMol/Descriptors/MolDescriptors.h>
#include <GraphMol/Descriptors/MolSurf.h>
#include <GraphMol/Fingerprints/MorganFingerprints.h>
#include <GraphMol/GraphMol.h>
#include <GraphMol/MolDraw2D/MolDraw2DSVG.h>
#include <GraphMol/MolDraw2D/MolDraw2DUtils.h>
#include <GraphMol/MolOps.h>
#include <GraphMol/SmilesParse/SmilesParse.h>
#include <GraphMol/Substruct/SubstructMatch.h>
#include <RDGeneral/RDLog.h>

#include <stdexcept>

#include "fragflow/src/chem/ffi.rs.h"

namespace fragflow {

void disable_rdkit_logging() {
  boost::logging::disable_logs("rdApp.error");
  boost::logging::disable_logs("rdApp.warning");
}

rust::Vec<AtomInfo> atoms(const ROMol &mol) {
  rust::Vec<AtomInfo> out;
  out.reserve(mol.getNumAtoms());
  for (const auto atom : mol.atoms()) {
    AtomInfo info;
    info.atomic_num = static_cast<uint8_t>(atom->getAtomicNum());
    info.formal_charge = static_cast<int8_t>(atom->getFormalCharge());
    info.aromatic = atom->getIsAromatic();
    info.hybridization = static_cast<uint8_t>(atom->getHybridization());
    info.total_hs = static_cast<uint8_t>(atom->getTotalNumHs(true));
    info.explicit_hs = static_cast<uint8_t>(atom->getNumExplicitHs());
    info.degree = static_cast<uint8_t>(atom->getDegree());
    out.push_back(info);
  }
  return out;
}

rust::Vec<BondInfo> bonds(const ROMol &mol) {
  rust::Vec<BondInfo> out;
  out.reserve(mol.getNumBonds());
  for (const auto bond : mol.bonds()) {
    BondInfo info;
    info.begin = bond->getBeginAtomIdx();
    info.end = bond->getEndAtomIdx();
    info.order = static_cast<uint8_t>(bond->getBondType());
    out.push_back(info);
  }
  return out;
}

std::unique_ptr<FragmentTemplates> new_fragment_templates() { return std::make_unique<FragmentTemplates>(); }

void push_fragment(FragmentTemplates &templates, rust::Str smiles) {
  std::shared_ptr<ROMol> mol(RDKit::SmilesToMol(std::string(smiles)));
  if (!mol) {
    throw std::invalid_argument("fragment SMILES does not parse: " + std::string(smiles));
  }
  templates.mols.push_back(std::move(mol));
}

std::shared_ptr<ROMol> assemble(const FragmentTemplates &templates, rust::Slice<const uint32_t> fragments,
                                rust::Slice<const uint32_t> bond_begin, rust::Slice<const uint32_t> bond_end) {
  if (bond_begin.size() != bond_end.size()) {
    throw std::invalid_argument("bond_begin and bond_end differ in length");
  }
  auto mol = std::make_unique<RDKit::RWMol>();
  for (auto f : fragments) {
    if (f >= templates.mols.size()) {
      throw std::out_of_range("fragment index " + std::to_string(f) + " is not in the library");
    }
    mol->insertMol(*templates.mols[f]);
  }
  const unsigned int n = mol->getNumAtoms();
  for (size_t i = 0; i < bond_begin.size(); ++i) {
    if (bond_begin[i] >= n || bond_end[i] >= n) {
      throw std::out_of_range("bond atom index out of range");
    }
    mol->addBond(bond_begin[i], bond_end[i], RDKit::Bond::SINGLE);
  }
  for (size_t i = 0; i < bond_begin.size(); ++i) {
    for (auto idx : {bond_begin[i], bond_end[i]}) {
      RDKit::Atom *atom = mol->getAtomWithIdx(idx);
      if (atom->getNumExplicitHs() > 0) {
        atom->setNumExplicitHs(atom->getNumExplicitHs() - 1);
      }
    }
  }
  RDKit::MolOps::sanitizeMol(*mol);
  return std::shared_ptr<ROMol>(mol.release());
}

rust::Vec<uint64_t> morgan_bits(const ROMol &mol, uint32_t radius, uint32_t n_bits) {
  std::unique_ptr<ExplicitBitVect> fp(RDKit::MorganFingerprints::getFingerprintAsBitVect(mol, radius, n_bits));
  rust::Vec<uint64_t> blocks;
  for (uint32_t i = 0; i < (n_bits + 63) / 64; ++i) {
    blocks.push_back(0);
  }
  for (uint32_t i = 0; i < n_bits; ++i) {
    if (fp->getBit(i)) {
      blocks[i / 64] |= uint64_t(1) << (i % 64);
    }
  }
  return blocks;
}

rust::Vec<uint8_t> mol_to_svg(const ROMol &mol, uint32_t width, uint32_t height) {
  RDKit::MolDraw2DSVG drawer(static_cast<int>(width), static_cast<int>(height));
  RDKit::MolDraw2DUtils::prepareAndDrawMolecule(drawer, mol);
  drawer.finishDrawing();
  const std::string text = drawer.getDrawingText();
  rust::Vec<uint8_t> bytes;
  bytes.reserve(text.size());
  for (char c : text) {
    bytes.push_back(static_cast<uint8_t>(c));
  }
  return bytes;
}

double descriptor(const ROMol &mol, Descriptor which) {
  switch (which) {
    case Descriptor::MolWt:
      return RDKit::Descriptors::calcAMW(mol);
    case Descriptor::LogP: {
      double logp = 0.0;
      double molar_refractivity = 0.0;
      RDKit::Descriptors::calcCrippenDescriptors(mol, logp, molar_refractivity);
      return logp;
    }
    case Descriptor::Tpsa:
      return RDKit::Descriptors::calcTPSA(mol);
    case Descriptor::Hbd:
      return RDKit::Descriptors::calcNumHBD(mol);
    case Descriptor::Hba:
      return RDKit::Descriptors::calcNumHBA(mol);
    case Descriptor::RotatableBonds:
      return RDKit::Descriptors::calcNumRotatableBonds(mol);
    case Descriptor::Rings:
      return RDKit::Descriptors::calcNumRings(mol);
  }
  throw std::invalid_argument("no such descriptor");
}

std::unique_ptr<SmartsQuery> parse_smarts(rust::Str smarts) {
  auto query = std::make_unique<SmartsQuery>();
  query->mol.reset(RDKit::SmartsToMol(std::string(smarts)));
  if (!query->mol) {
    throw std::invalid_argument("RDKit does not parse this SMARTS");
  }
  return query;
}

bool has_substructure(const ROMol &mol, const SmartsQuery &query) {
  RDKit::MatchVectType match;
  return RDKit::SubstructMatch(mol, *query.mol, match);
}

uint32_t rotatable_bonds_strict(const ROMol &mol) {
  return RDKit::Descriptors::calcNumRotatableBonds(mol, RDKit::Descriptors::Strict);
}

std::shared_ptr<ROMol> without_hs(const ROMol &mol) {
  return std::shared_ptr<ROMol>(RDKit::MolOps::removeHs(mol));
}

rust::Vec<MorganCount> morgan_counts(const ROMol &mol, uint32_t radius) {
  std::unique_ptr<RDKit::SparseIntVect<std::uint32_t>> fp(RDKit::MorganFingerprints::getFingerprint(mol, radius));
  rust::Vec<MorganCount> out;
  for (const auto &[id, count] : fp->getNonzeroElements()) {
    MorganCount element;
    element.id = id;
    element.count = static_cast<uint32_t>(count);
    out.push_back(element);
  }
  return out;
}

StereoAndRings stereo_and_rings(const ROMol &mol) {
  StereoAndRings out;
  ROMol copy(mol);
  RDKit::MolOps::assignStereochemistry(copy, false, true, true);
  out.stereocentres = 0;
  for (const auto atom : copy.atoms()) {
    if (atom->hasProp(RDKit::common_properties::_CIPCode) ||
        atom->hasProp(RDKit::common_properties::_ChiralityPossible)) {
      ++out.stereocentres;
    }
  }
  out.spiro_atoms = RDKit::Descriptors::calcNumSpiroAtoms(mol);
  out.bridgehead_atoms = RDKit::Descriptors::calcNumBridgeheadAtoms(mol);
  out.macrocycles = 0;
  for (const auto &ring : mol.getRingInfo()->atomRings()) {
    if (ring.size() > 8) {
      ++out.macrocycles;
    }
  }
  return out;
}

uint32_t count_matches(const ROMol &mol, const SmartsQuery &query) {
  std::vector<RDKit::MatchVectType> matches;
  return RDKit::SubstructMatch(mol, *query.mol, matches);
}

uint32_t rings_without(const ROMol &mol, const SmartsQuery &query) {
  std::unique_ptr<ROMol> rest(RDKit::deleteSubstructs(mol, *query.mol));
  RDKit::VECT_INT_VECT rings;
  return static_cast<uint32_t>(RDKit::MolOps::findSSSR(*rest, rings));
}

}  // namespace fragflow
