//! Oxford step-counter validation files. (Implementation in progress.)
