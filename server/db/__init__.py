"""The database: the declarative base, engines and sessions, migrations, and what refers to stored files."""
