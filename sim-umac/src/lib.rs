//! sim-umac: a fake Turbo PMAC / UMAC that answers the PMAC Ethernet
//! protocol from a physics simulation of the hybrid conveying mechanism.
