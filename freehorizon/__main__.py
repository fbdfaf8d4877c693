from freehorizon.cli import app

app()
