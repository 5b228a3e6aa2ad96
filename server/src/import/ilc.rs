//! Microsoft Indoor Location Competition 2.0 path files. (Implementation in progress.)
