//! Scripted device tests: the script language, its parser and its runner.
