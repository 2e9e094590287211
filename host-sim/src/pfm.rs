//! PFM depth files as the REDNet family writes them.
