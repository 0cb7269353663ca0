# tests/jobs — job files and the batch runner (link lamina_jobs).
