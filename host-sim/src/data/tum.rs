//! Reading sequences in the TUM RGB-D layout.
