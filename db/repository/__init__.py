"""Repository functions: a session first, then keyword-only arguments. Routes and runners
call these; nothing outside db/ builds queries."""
