//! The project's own cxx bridge over Debian's RDKit, for what `rdkit-sys` 0.3 does not expose.
//! It shares `rdkit-sys`'s `ROMol` type, so molecules move freely between the two bridges.

#[cxx::bridge(namespace = "fragflow")]
pub(crate) mod bridge {
    /// One atom as RDKit perceives it after sanitisation.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    struct AtomInfo {
        atomic_num: u8,
        formal_charge: i8,
        aromatic: bool,
        /// RDKit's `Atom::HybridizationType` as an integer (see [`super::Hybridization`]).
        hybridization: u8,
        /// `GetTotalNumHs(includeNeighbors = true)`.
        total_hs: u8,
        explicit_hs: u8,
        degree: u8,
    }

    /// One bond: its two atom indices and RDKit's `Bond::BondType` as an integer.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    struct BondInfo {
        begin: u32,
        end: u32,
        order: u8,
    }

    /// One of RDKit's descriptors (see `descriptor` in bridge.h).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    #[repr(u8)]
    enum Descriptor {
        MolWt,
        LogP,
        Tpsa,
        Hbd,
        Hba,
        RotatableBonds,
        Rings,
    }

    /// One element of an unfolded Morgan count fingerprint.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    struct MorganCount {
        id: u32,
        count: u32,
    }

    /// What the synthetic-accessibility score penalises (see `stereo_and_rings` in bridge.h).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    struct StereoAndRings {
        stereocentres: u32,
        spiro_atoms: u32,
        bridgehead_atoms: u32,
        macrocycles: u32,
    }

    unsafe extern "C++" {
        include!("fragflow/src/chem/cpp/bridge.h");

        #[namespace = "RDKit"]
        type ROMol = rdkit_sys::ro_mol_ffi::ROMol;
        type FragmentTemplates;
        type SmartsQuery;

        fn disable_rdkit_logging();
        fn atoms(mol: &ROMol) -> Vec<AtomInfo>;
        fn bonds(mol: &ROMol) -> Vec<BondInfo>;
        fn new_fragment_templates() -> UniquePtr<FragmentTemplates>;
        fn push_fragment(templates: Pin<&mut FragmentTemplates>, smiles: &str) -> Result<()>;
        fn assemble(
            templates: &FragmentTemplates,
            fragments: &[u32],
            bond_begin: &[u32],
            bond_end: &[u32],
        ) -> Result<SharedPtr<ROMol>>;
        fn morgan_bits(mol: &ROMol, radius: u32, n_bits: u32) -> Vec<u64>;
        fn mol_to_svg(mol: &ROMol, width: u32, height: u32) -> Vec<u8>;
        fn descriptor(mol: &ROMol, which: Descriptor) -> f64;
        fn parse_smarts(smarts: &str) -> Result<UniquePtr<SmartsQuery>>;
        fn has_substructure(mol: &ROMol, query: &SmartsQuery) -> bool;
        fn count_matches(mol: &ROMol, query: &SmartsQuery) -> u32;
        fn rings_without(mol: &ROMol, query: &SmartsQuery) -> u32;
        fn rotatable_bonds_strict(mol: &ROMol) -> u32;
        fn without_hs(mol: &ROMol) -> SharedPtr<ROMol>;
        fn morgan_counts(mol: &ROMol, radius: u32) -> Vec<MorganCount>;
        fn stereo_and_rings(mol: &ROMol) -> StereoAndRings;
    }
}
