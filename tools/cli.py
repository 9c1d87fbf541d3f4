import click
@click.group()
def main():
    """khepera"""
