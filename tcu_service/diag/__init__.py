"""The TCU's diagnostics: UDS server (:mod:`.server`), fault memory (:mod:`.memory`), persistent
store (:mod:`.store`) and the node/shell glue (:mod:`.hook`). docs/DIAGNOSTICS.md describes them."""
