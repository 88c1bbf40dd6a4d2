-- The database's identity, written once. The data directory records which database its
-- uploads belong to (its `.occsim-database` file), so a server never treats another
-- database's uploads as its own left-overs.
CREATE TABLE instance (
    id TEXT NOT NULL
);
INSERT INTO instance (id) VALUES (lower(hex(randomblob(16))));
