"""Request and response bodies of the REST API (DESIGN.md section 5), one module per resource."""
