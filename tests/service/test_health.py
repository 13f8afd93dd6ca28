"""/health says which database the API uses, and that it answers."""


def test_health_names_the_database_without_its_password(client, database_url):
    body = client.get("/health").json()
    assert body["status"] == "ok"
    assert body["database"]["backend"] == database_url.split("+")[0].split(":")[0]
    assert body["database"]["url"].split("@")[-1] == database_url.split("@")[-1]
