//! Dead reckoning with honest uncertainty. (Implementation in progress.)
