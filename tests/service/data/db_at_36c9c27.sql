-- A database created by fluorosim at commit 36c9c27 (the spectra chain at Alembic revision 0002, which then
-- also created the service's jobs tables): two jobs (one succeeded, with its result; one queued) and one user
-- record. The shipped catalog's rows and the meta row are left out (the seeder adds them again on open).
-- Made by running that commit's spectra_db.get_engine, service.store.JobStore and SpectraRepository.add;
-- rows written with sqlite3's iterdump().
BEGIN TRANSACTION;
CREATE TABLE alembic_version (
	version_num VARCHAR(32) NOT NULL, 
	CONSTRAINT alembic_version_pkc PRIMARY KEY (version_num)
);
INSERT INTO "alembic_version" VALUES('0002');
CREATE TABLE job_results (
	job_id VARCHAR(32) NOT NULL, 
	body TEXT NOT NULL, 
	PRIMARY KEY (job_id), 
	FOREIGN KEY(job_id) REFERENCES jobs (id) ON DELETE CASCADE
);
INSERT INTO "job_results" VALUES('a9498c3842d045d89fa0ffbc9505af2a','{"ledger": {"R": 0.25}}');
CREATE TABLE jobs (
	id VARCHAR(32) NOT NULL, 
	kind VARCHAR(20) NOT NULL, 
	status VARCHAR(20) NOT NULL, 
	cache_key VARCHAR(64), 
	code_version VARCHAR(64) NOT NULL, 
	request TEXT NOT NULL, 
	photons BIGINT, 
	progress FLOAT NOT NULL, 
	stage VARCHAR(100), 
	error TEXT, 
	cancel_requested BOOLEAN NOT NULL, 
	attempts INTEGER NOT NULL, 
	worker VARCHAR(100), 
	created_at DATETIME NOT NULL, 
	started_at DATETIME, 
	finished_at DATETIME, 
	updated_at DATETIME NOT NULL, 
	PRIMARY KEY (id)
);
INSERT INTO "jobs" VALUES('a9498c3842d045d89fa0ffbc9505af2a','simulation','succeeded','aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa','0.1.0','{"scene": "a"}',10,1.0,NULL,NULL,0,1,'w1','2026-12-17 11:56:45.823564','2026-12-17 11:56:45.848943','2026-12-17 11:56:45.871541','2026-12-17 11:56:45.871541');
INSERT INTO "jobs" VALUES('8887e9f9516c4cb394592f2578599c24','simulation','queued','bbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbbb','0.1.0','{"scene": "b"}',20,0.0,NULL,NULL,0,0,NULL,'2026-12-17 11:56:45.843709',NULL,NULL,'2026-12-17 11:56:45.843709');
CREATE TABLE meta (
	"key" VARCHAR(100) NOT NULL, 
	value TEXT NOT NULL, 
	PRIMARY KEY ("key")
);
CREATE TABLE records (
	pk INTEGER NOT NULL, 
	record_id VARCHAR(100) NOT NULL, 
	version INTEGER NOT NULL, 
	name VARCHAR(200) NOT NULL, 
	kind VARCHAR(20) NOT NULL, 
	solvent VARCHAR(200), 
	"extinction_peak_per_M_per_cm" FLOAT, 
	extinction_peak_nm FLOAT, 
	quantum_yield FLOAT, 
	excitation_max_nm FLOAT, 
	emission_max_nm FLOAT, 
	origin TEXT NOT NULL, 
	license TEXT NOT NULL, 
	reference TEXT, 
	notes TEXT, 
	shipped BOOLEAN NOT NULL, 
	created_at DATETIME NOT NULL, 
	PRIMARY KEY (pk), 
	CONSTRAINT uq_record_version UNIQUE (record_id, version)
);
INSERT INTO "records" VALUES(13,'old_user_dye',1,'A dye stored by the start commit','dye',NULL,NULL,NULL,0.5,450.0,520.0,'test','CC0',NULL,NULL,0,'2026-12-17 11:56:57.156899');
CREATE TABLE spectra (
	pk INTEGER NOT NULL, 
	record_pk INTEGER NOT NULL, 
	role VARCHAR(40) NOT NULL, 
	variant VARCHAR(100) NOT NULL, 
	is_default BOOLEAN NOT NULL, 
	units VARCHAR(40) NOT NULL, 
	n_points INTEGER NOT NULL, 
	wavelength_nm BLOB NOT NULL, 
	"values" BLOB NOT NULL, 
	quantity TEXT NOT NULL, 
	origin TEXT NOT NULL, 
	repository TEXT NOT NULL, 
	path TEXT NOT NULL, 
	"commit" VARCHAR(64) NOT NULL, 
	license TEXT NOT NULL, 
	transformation TEXT NOT NULL, 
	source_file TEXT NOT NULL, 
	PRIMARY KEY (pk), 
	CONSTRAINT uq_spectrum_role_variant UNIQUE (record_pk, role, variant), 
	FOREIGN KEY(record_pk) REFERENCES records (pk) ON DELETE CASCADE
);
INSERT INTO "spectra" VALUES(33,13,'excitation','default',1,'M^-1 cm^-1',3,X'00000000000079400000000000207C400000000000407F40',X'0000000000408F4000000000006AE8400000000000409F40','','test','','','','CC0','none','');
INSERT INTO "spectra" VALUES(34,13,'emission','default',1,'relative',3,X'0000000000007E4000000000004080400000000000808140',X'9A9999999999B93F000000000000F03F9A9999999999C93F','','test','','','','CC0','none','');
CREATE INDEX ix_records_record_id ON records (record_id);
CREATE INDEX ix_spectra_record_pk ON spectra (record_pk);
CREATE INDEX ix_jobs_status_created ON jobs (status, created_at);
CREATE INDEX ix_jobs_kind_created ON jobs (kind, created_at);
CREATE INDEX ix_jobs_created ON jobs (created_at);
CREATE INDEX ix_jobs_cache_key ON jobs (cache_key);
COMMIT;
