"""HTTP routes: thin functions that validate, call the store or repository, and shape the response."""
