from enquery.cli import main

main()
