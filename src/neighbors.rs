//! Cell-linked neighbour search.
