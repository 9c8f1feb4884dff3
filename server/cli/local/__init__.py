"""The commands that need no service: they run the learning core or open the database."""
